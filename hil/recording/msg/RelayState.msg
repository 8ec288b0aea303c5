# Relay and electromagnet as the relay driver sees them (hil/state/relay).
# stamp: bus time of the sample.
builtin_interfaces/Time stamp

bool energized                       # relay closed, magnet energized (pin level read back)
bool armed                           # an arm was accepted and its window is still open
uint32 challenge                     # the token the next ReleaseArm must carry
float64 arm_remaining                # [s] time left in the arm window, 0 when not armed
builtin_interfaces/Time released_at  # bus time the relay opened; 0 while it never has
uint32 rejected                      # arm/release commands refused so far
uint32 malformed                     # payloads on the command keys that failed to decode
string state                         # driver lifecycle state
string detail                        # reason of the last refusal, watchdog or bus status
