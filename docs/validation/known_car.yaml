# What a user knows of the docs' car (docs/validation/real_car.yaml) before identifying
# it: the default file, the mass weighed on a scale and the hub motors' datasheet
# (stall torque, no-load speed, power). The servo, the tyre, J_z, the rolling
# resistance and the motors' lag are left at the default file's: identify finds them.
/**:
  ros__parameters:
    vehicle:
      mass: 3.8                      # kg, weighed
    actuators:
      motor:
        stall_torque: 0.6            # N m at the wheel, datasheet
        no_load_speed: 250.0         # rad/s at the wheel, datasheet
        max_power: 30.0              # W, datasheet
