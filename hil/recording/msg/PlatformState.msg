# Mobile platform: centre of its top surface and its horizontal velocity.
# SI units, world frame with z up. stamp: bus time of the sample.
builtin_interfaces/Time stamp

float64 x_m           # [m] platform centre x
float64 y_m           # [m] platform centre y
float64 z_m           # [m] platform top surface z
float64 x_m_dot       # [m/s] platform velocity x
float64 y_m_dot       # [m/s] platform velocity y
