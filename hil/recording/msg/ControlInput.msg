# Control inputs: thrust, body torques, cable force, virtual force f_xi.
# One flat float64 field per column of the canonical flight frame (same names);
# SI units, world frame with z up. stamp: bus time of the sample.
builtin_interfaces/Time stamp

float64 f       # [N] collective thrust f
float64 tau_x   # [N m] body torque x
float64 tau_y   # [N m] body torque y
float64 tau_z   # [N m] body torque z
float64 f_l     # [N] cable generalized force f_l (hover: -m g)
float64 f_xi_x  # [N] virtual control force f_xi x (16)
float64 f_xi_y  # [N] virtual control force f_xi y
float64 f_xi_z  # [N] virtual control force f_xi z
