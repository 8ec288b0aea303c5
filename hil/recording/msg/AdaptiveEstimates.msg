# Adaptive estimates omega_hat of the resistance coefficients, (17).
# One flat float64 field per column of the canonical flight frame (same names);
# SI units, world frame with z up. stamp: bus time of the sample.
builtin_interfaces/Time stamp

float64 omega_hat_x1  # [N s/m] estimate of d_x + d_p
float64 omega_hat_x2  # [N s/m] estimate of d_p (x row)
float64 omega_hat_y1  # [N s/m] estimate of d_y + d_p
float64 omega_hat_y2  # [N s/m] estimate of d_p (y row)
float64 omega_hat_z1  # [N s/m] estimate of d_z + d_p
float64 omega_hat_z2  # [N s/m] estimate of d_p (z row)
float64 omega_hat_l1  # [N s/m] estimate of d_l + d_p
float64 omega_hat_l2  # [N s/m] estimate of d_p (l row)
