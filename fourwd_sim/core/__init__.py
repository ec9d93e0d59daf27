"""
The physics core: tyre, vehicle, integrator, reference model, controller.

Pure numpy/scipy/numba; importing it never loads rclpy. One model contract,
:func:`fourwd_sim.core.vehicle.f` ``(t, x, u, params) -> xdot``, and five ways to run it:

* :class:`~fourwd_sim.core.integrator.Integrator`: one car, fixed steps with a held input;
  for your own loop (a controller in Python, a co-simulation).
* :class:`~fourwd_sim.core.integrator.BatchIntegrator`: many cars (or one car many times:
  parameter sweeps, the limits maps) stepped together, in parallel if asked.
* :class:`~fourwd_sim.core.session.Session`: N cars on one time line with command timeouts
  and resets, what the simulator node runs; for a loop of your own on wall or sim time.
* :func:`~fourwd_sim.core.scenario.simulate`: a whole scripted scenario (inputs over time)
  in one compiled call; the fastest, what ``fourwd-sim simulate`` runs.
* :func:`~fourwd_sim.core.closed_loop.run`: reference model, controller and car together
  on one time line (the report's Figure 1 without ROS); what the acceptance metrics use.
"""
from .errors import FourWDError, InputError, ParameterError
from .flat_keys import from_flat
from .paramfile import default_params, load_params
from .params import ModelParams, ReferenceParams, VehicleParams
from .surfaces import SURFACES, TyreParams

__all__ = ['FourWDError', 'InputError', 'ParameterError', 'SURFACES', 'ModelParams',
           'ReferenceParams', 'TyreParams', 'VehicleParams', 'default_params', 'from_flat',
           'load_params']
