# A drive for `fourwd-sim identify`: a `driver` script (s, rad, m/s^2, each held from
# its t on) through reference_model and controller. It gives identify what it fits from:
#   - straight accelerations at three levels (the friction slope, from the wheels' slip),
#   - steady corners at one speed, left and right, gentle to moderate (the axle
#     cornering stiffnesses: each corner held 4 s, a steady state for the last 3),
#   - steering steps at held speed (the steering servo: commanded against measured).
# README "Model verification" records it and identifies from the bag:
#   driver --ros-args -p use_sim_time:=true -p scenario:=config/identification_drive.yaml
inputs:
  - {t: 0.0, steering: 0.0, acceleration: 0.5}     # straight, gently to 1.5 m/s
  - {t: 3.0, steering: 0.0, acceleration: 1.0}     # harder, to 2.5 m/s
  - {t: 4.0, steering: 0.0, acceleration: 0.25}    # gently to 3.0 m/s
  - {t: 6.0, steering: 0.0, acceleration: 0.0}     # cruise at 3 m/s
  - {t: 7.0, steering: 0.01, acceleration: 0.0}    # corners: a_y 0.3 to 1.6 m/s^2
  - {t: 11.0, steering: -0.02, acceleration: 0.0}
  - {t: 15.0, steering: 0.035, acceleration: 0.0}
  - {t: 19.0, steering: -0.05, acceleration: 0.0}
  - {t: 23.0, steering: 0.0, acceleration: 0.0}
  - {t: 24.0, steering: 0.06, acceleration: 0.0}   # steering steps
  - {t: 25.0, steering: -0.06, acceleration: 0.0}
  - {t: 26.0, steering: 0.0, acceleration: 0.0}
  - {t: 27.0, steering: 0.0, acceleration: -1.0}   # brake to rest
  - {t: 30.0, steering: 0.0, acceleration: 0.0}
