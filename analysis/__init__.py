"""Flight-log analysis: the metrics of the paper's Tables II and III."""
