# Reference alpha_d = [x, y, z, l]_d and its first two derivatives.
# One flat float64 field per column of the canonical flight frame (same names);
# SI units, world frame with z up. stamp: bus time of the sample.
builtin_interfaces/Time stamp

float64 x_d       # [m] desired x
float64 y_d       # [m] desired y
float64 z_d       # [m] desired z
float64 l_d       # [m] desired cable length
float64 x_d_dot   # [m/s] desired x rate
float64 y_d_dot   # [m/s] desired y rate
float64 z_d_dot   # [m/s] desired z rate
float64 l_d_dot   # [m/s] desired cable length rate
float64 x_d_ddot  # [m/s^2] desired x acceleration
float64 y_d_ddot  # [m/s^2] desired y acceleration
float64 z_d_ddot  # [m/s^2] desired z acceleration
float64 l_d_ddot  # [m/s^2] desired cable length acceleration
