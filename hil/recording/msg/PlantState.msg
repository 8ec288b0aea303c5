# Plant state: quadrotor, cable and payload.
# One flat float64 field per column of the canonical flight frame (same names);
# SI units, world frame with z up. stamp: bus time of the sample.
builtin_interfaces/Time stamp

float64 x             # [m] quadrotor position x
float64 y             # [m] quadrotor position y
float64 z             # [m] quadrotor position z (up)
float64 l             # [m] cable length
float64 theta_x       # [rad] payload swing angle theta_x
float64 theta_y       # [rad] payload swing angle theta_y
float64 x_dot         # [m/s] quadrotor velocity x
float64 y_dot         # [m/s] quadrotor velocity y
float64 z_dot         # [m/s] quadrotor velocity z
float64 l_dot         # [m/s] cable length rate
float64 theta_x_dot   # [rad/s] swing rate theta_x
float64 theta_y_dot   # [rad/s] swing rate theta_y
float64 qw            # [1] attitude quaternion w (body to world)
float64 qx            # [1] attitude quaternion x
float64 qy            # [1] attitude quaternion y
float64 qz            # [1] attitude quaternion z
float64 omega_x       # [rad/s] body angular rate about body x
float64 omega_y       # [rad/s] body angular rate about body y
float64 omega_z       # [rad/s] body angular rate about body z
float64 x_p           # [m] payload position x
float64 y_p           # [m] payload position y
float64 z_p           # [m] payload position z
float64 x_p_dot       # [m/s] payload velocity x
float64 y_p_dot       # [m/s] payload velocity y
float64 z_p_dot       # [m/s] payload velocity z
float64 payload_mode  # [1] 0 on cable, 1 free flight, 2 on platform, 3 on ground
float64 tension       # [N] cable tension d_l*l_dot - f_l (negative: slack)
