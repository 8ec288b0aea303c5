# A discrete event of the flight: mode change, payload release, touchdown, fault, note.
builtin_interfaces/Time stamp

string kind       # short machine-readable name, e.g. "release", "touchdown", "fault"
string detail     # free text for people
float64[] values  # numbers that go with the event (meaning depends on kind)
