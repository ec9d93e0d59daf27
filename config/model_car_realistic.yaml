# The default 1:10 car (config/model_car.yaml) with what the real car adds: a
# steering servo, hub motors with a torque-speed envelope, load transfer, and the
# sensors a controller on the car reads. Everything here is off in model_car.yaml.
# Use it like the default file: `fourwd-sim simulate --params` this file, or give it
# to every node (--params-file); `feedback: sensors` makes the controller use the
# IMU and the encoders instead of ground truth. Values are 1:10-class; the source
# of each is in its comment. SI units throughout.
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
      wheel_inertia: 0.0001          # kg m^2, J_w per wheel (hub motor rotor included)
      max_steering_angle: 0.4        # rad
      max_wheel_torque: 0.6          # N m per wheel
      rolling_resistance: 0.015      # 1, f_r
      # CoG of a 1:10 touring car with its battery flat in the chassis: 45-55 mm
      # (F1TENTH's car with its compute stack: about 70 mm over a 0.26 m track)
      cog_height: 0.05               # m
      roll_stiffness_front_share: 0.55   # a stiffer front anti-roll bar: understeer
    tyre:
      surface: dry_asphalt
    reference:
      understeer_gradient: 0.005     # rad/(m/s^2)
      friction_margin: 0.85
      steering_mode: steer
    actuators:
      steering:
        # one 50 Hz servo frame plus the servo's own processing
        dead_time: 0.02              # s
        # F1TENTH gym's steering velocity limit (sv_max 3.2 rad/s) at the wheels
        rate_limit: 3.2              # rad/s
        # a loaded digital servo's position loop, about a tenth of Autoware's
        # full-size steer_time_constant 0.27 s
        time_constant: 0.03          # s
        # servo dead band 2-4 us of a 1000 us stroke over +-0.4 rad
        dead_band: 0.002             # rad
        bias: 0.003                  # rad, a servo trimmed to within a spline tooth
      motor:
        # sized to the default car's 0.6 N m torque limit
        stall_torque: 0.6            # N m at the wheel
        # about 12.5 m/s at r_0 = 0.05 m: a 1:10 car's top speed on 2S LiPo
        no_load_speed: 250.0         # rad/s at the wheel
        # per hub motor: below the 37.5 W the back-EMF line alone allows, so it binds
        max_power: 30.0              # W
        time_constant: 0.005         # s, the ESC's current loop
        dead_time: 0.005             # s, one 200 Hz ESC update
simulator:
  ros__parameters:
    sensors:
      imu:
        # MPU-6050-class IMU at 100 Hz behind a 5 ms driver delay; white noise
        # from its densities (0.005 deg/s/sqrt(Hz), 400 ug/sqrt(Hz)) over 50 Hz
        rate_hz: 100.0
        dead_time: 0.005             # s
        gyro_noise: 0.0006           # rad/s per sample
        accel_noise: 0.03            # m/s^2 per sample
        gyro_bias_walk: 0.0001       # rad/s/sqrt(s)
      encoder:
        rate_hz: 100.0
        ticks_per_rev: 512           # a magnetic encoder on the hub motor (AS5047-class)
      seed: 1
controller:
  ros__parameters:
    feedback: sensors
# the same car in one process: its sensors and a controller reading them
closed_loop:
  ros__parameters:
    sensors:
      imu: {rate_hz: 100.0, dead_time: 0.005, gyro_noise: 0.0006, accel_noise: 0.03,
            gyro_bias_walk: 0.0001}
      encoder: {rate_hz: 100.0, ticks_per_rev: 512}
      seed: 1
    feedback: sensors
