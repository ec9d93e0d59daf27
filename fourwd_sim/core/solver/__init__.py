"""Time integration of the model: the implicit integrator, actuators, the scenario kernel."""
