# Drive command of a car with front-wheel (Ackermann) steering.
# Written for fourwd_sim from the field list of the ROS ackermann_msgs package so that a
# machine without a ROS distro can talk to stacks that send it; on a ROS install the
# distro's ackermann_msgs is used instead. The type hash is checked against Jazzy's.
float32 steering_angle           # virtual front-wheel angle, rad, positive = left
float32 steering_angle_velocity  # rad/s; 0 = as fast as possible
float32 speed                    # m/s
float32 acceleration             # m/s^2; 0 = as fast as possible
float32 jerk                     # m/s^3; 0 = as fast as possible
