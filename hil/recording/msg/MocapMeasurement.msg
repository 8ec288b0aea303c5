# Motion-capture measurements of the quadrotor and payload positions.
# One flat float64 field per column of the canonical flight frame (same names);
# SI units, world frame with z up. stamp: bus time of the sample.
builtin_interfaces/Time stamp

float64 x_meas    # [m] measured quadrotor x
float64 y_meas    # [m] measured quadrotor y
float64 z_meas    # [m] measured quadrotor z
float64 x_p_meas  # [m] measured payload x
float64 y_p_meas  # [m] measured payload y
float64 z_p_meas  # [m] measured payload z
