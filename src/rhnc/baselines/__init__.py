"""Reference solutions: closed-form minimum jerk, Riccati (LQ) optimum, online NMPC (Cartesian and joint space)."""
