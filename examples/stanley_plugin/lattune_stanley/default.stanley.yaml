# The Stanley lateral controller's parameters (lattune_stanley, an example lattune plugin).
# lattune tunes the gains and writes this file back with only their values changed.
stanley:
  gains:
    k: 1.0             # cross-track gain k (1/s): atan(k e / (k_soft + v))
    k_soft: 1.0        # softening speed k_soft (m/s): keeps the law finite at standstill
    k_yaw: 0.1         # yaw-rate damping k_yaw (s), on the yaw rate's error
  vehicle:
    wheelbase: 2.79    # L, front to rear axle (m)
    max_steer: 0.61    # the largest steering angle |δ| (rad)
    steer_tau: 0.2     # the steering's first-order lag τ (s)
    steer_delay: 0.0   # the steering's dead time (s)
