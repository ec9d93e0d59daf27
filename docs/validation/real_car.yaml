# The "real car" of docs/validation.md: a car the package never saw. The realistic
# 1:10 car with another servo (slower, later), another tyre (wet asphalt), a heavier
# body (J_z), and noisier sensors with a gyro bias. tools/real_car_bags.py records it
# with only what a real car has; validate and identify are shown against it.
/**:
  ros__parameters:
    vehicle:
      mass: 3.8                      # kg
      yaw_inertia: 0.062             # kg m^2
      cog_to_front_axle: 0.16        # m
      cog_to_rear_axle: 0.17         # m
      track_width: 0.24              # m
      wheel_radius: 0.05             # m
      max_steering_angle: 0.4        # rad
      max_wheel_torque: 0.6          # N m
      rolling_resistance: 0.02       # 1
    tyre:
      surface: wet_asphalt
    actuators:
      steering:
        dead_time: 0.04              # s
        rate_limit: 2.5              # rad/s
        time_constant: 0.06          # s
        dead_band: 0.002             # rad
        bias: 0.004                  # rad
      motor:
        stall_torque: 0.6            # N m
        no_load_speed: 250.0         # rad/s
        max_power: 30.0              # W
        time_constant: 0.01          # s
        dead_time: 0.005             # s
simulator:
  ros__parameters:
    sensors:
      imu:
        rate_hz: 100.0
        dead_time: 0.005             # s
        gyro_noise: 0.001            # rad/s per sample
        accel_noise: 0.05            # m/s^2 per sample
        gyro_bias_walk: 0.0002       # rad/s/sqrt(s)
      encoder:
        rate_hz: 100.0
        ticks_per_rev: 512
      seed: 7
