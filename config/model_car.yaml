# Default 1:10 four-wheel-drive model car, read by every node (wildcard
# section) and by the fourwd-sim CLI. SI units throughout.
# The report gives no vehicle numbers; these are F1TENTH-class 1:10 values.
# These are also the schema's defaults: a node or `fourwd-sim` given no file
# builds this same car (docs/parameters.md lists every key, unit and range).
/**:
  ros__parameters:
    vehicle:
      mass: 3.5                      # kg
      yaw_inertia: 0.047             # kg m^2
      cog_to_front_axle: 0.16        # m, l_f
      cog_to_rear_axle: 0.17         # m, l_r
      track_width: 0.24              # m, the report's l_w
      wheel_radius: 0.05             # m, unloaded r_0
      tyre_vertical_stiffness: 20000.0  # N/m, k_w
      wheel_inertia: 0.0001          # kg m^2, J_w per wheel
      # Command limits (nodes and `fourwd-sim simulate` clamp to them; .inf:
      # no limit); rolling resistance lets a coasting car come to rest.
      max_steering_angle: 0.4        # rad
      max_wheel_torque: 0.6          # N m per wheel
      rolling_resistance: 0.015      # 1, f_r
    tyre:
      surface: dry_asphalt           # one of Table 2, or give c1, c2, c3
    reference:
      understeer_gradient: 0.005     # rad/(m/s^2): the reference understeers by design
      friction_margin: 0.85          # |v_r r_r| <= 0.85 mu_peak g
      steering_mode: steer           # steer | torque_only (reference and controller)
