# Proof of life of one bench process, published on hil/heartbeat/<process>.
# stamp: bus time of the beat.
builtin_interfaces/Time stamp

string process  # the process name (the last chunk of the key)
uint32 seq      # counts up from 0 at the start of the process
string state    # the process's own state, e.g. a driver lifecycle state
