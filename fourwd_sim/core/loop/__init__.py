"""
What runs the model on a time line.

The stepping session of N cars, time keeping, sensors, the reference and control loops,
scenarios and driver scripts, the offline manoeuvres.
"""
