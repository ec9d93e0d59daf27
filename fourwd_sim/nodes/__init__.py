"""
rclpy nodes: thin shells that convert messages and keep time; the core does the physics.

Run them through their console scripts (:mod:`fourwd_sim.entry`).
"""
