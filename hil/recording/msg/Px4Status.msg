# The PX4 vehicle as the PX4 driver sees it (hil/state/px4). stamp: bus time of the sample.
builtin_interfaces/Time stamp

bool connected         # the vehicle's HEARTBEAT is being received
bool armed
bool offboard          # PX4 reports the OFFBOARD main mode
bool failsafe          # PX4 reports CRITICAL or EMERGENCY while armed
bool offboard_lost     # the vehicle left offboard without being asked
uint8 main_mode        # PX4 custom main mode (px4_custom_mode.h)
uint8 sub_mode         # PX4 custom sub mode
string mode            # readable mode, e.g. OFFBOARD or AUTO.LOITER
float64 heartbeat_age  # [s] since the last vehicle HEARTBEAT
string state           # driver lifecycle state
string detail          # the driver's last fault or note
