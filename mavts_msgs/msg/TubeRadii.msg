# Radii of the tube of Proposition 2 (41) around the nominal trajectory.
float64 attitude_error           # bound L_R on ||e_Rbar|| [dimensionless, sin-like attitude error]
float64 angular_velocity_rad_s   # bound on ||omega0 - omegabar0|| [rad/s]
float64 position_m               # bound on ||p0 - pbar0|| [m]
float64 velocity_m_s             # bound on ||v0 - vbar0|| [m/s]
float64 force_n                  # Delta_F, bound on ||F0d - Fbar0|| [N]
float64 torque_nm                # Delta_tau, bound on ||tau0d - taubar0|| [N m]
