# Parameters that reproduce the beta and r columns of the report's Tables 3-5
# (linear model, Eq. 3.27-3.28) to within 0.05 %. Found by least-squares fit
# (fourwd-sim identify on the tables, see fourwd_sim/analysis/report_tables.py).
# Only C_f/m, C_r/m, l_f and l_r are identifiable from steady states; the mass
# is set to the model car's 3.5 kg and the stiffnesses scaled with it; the yaw
# inertia (which steady states do not depend on) to m l_f l_r, a dynamic
# index of 1, so that the nonlinear model accepts the set too.
# Note: these lever arms (L = 1.35 m) are not the 1:10 car's, and this set is
# oversteering (C_r l_r < C_f l_f) - the report's simulation did not use the
# neutral-steer 2 c Fz stiffnesses it derives. Its alpha columns match other
# lever arms still; the report is inconsistent there.
/**:
  ros__parameters:
    vehicle:
      mass: 3.5
      yaw_inertia: 1.5215
      cog_to_front_axle: 0.807590448
      cog_to_rear_axle: 0.538318690
      track_width: 0.24
      wheel_radius: 0.05
      tyre_vertical_stiffness: 20000.0
      wheel_inertia: 0.0001
    tyre:
      surface: dry_asphalt
    reference:
      front_axle_cornering_stiffness: 5696.80119
      rear_axle_cornering_stiffness: 3061.54330
