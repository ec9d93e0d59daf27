"""
rosbag2 bags (MCAP by default) written and read with the ``rosbags`` library.

Messages are stored as the CDR bytes rclpy receives, so ``ros2 bag info`` and
``ros2 bag play`` read them on a Jazzy install.
"""
