"""
The physics core, no ROS: the model, its solver, the controller, and the loops that run them.

Pure numpy/scipy/numba; importing it never loads rclpy (nor numba, until a kernel runs).
Layered one way, each subpackage importing only from those before it: :mod:`.model` (tyre,
two-track vehicle), :mod:`.solver` (integrator, actuators, the scenario kernel),
:mod:`.control` (chapter 3 reference model, tracking controller, observer), :mod:`.loop`
(time lines, sensors, scenarios); the parameters come from :mod:`fourwd_sim.params`.

One model contract, :func:`f` ``(t, x, u, params) -> xdot``, and five ways to run it:

* :class:`Integrator`: one car, fixed steps with a held input; for your own loop (a
  controller in Python, a co-simulation).
* :class:`BatchIntegrator`: many cars (or one car many times: parameter sweeps, the limits
  maps) stepped together, in parallel if asked.
* :class:`SteppingSession`: N cars on one time line with command timeouts and resets, what
  the simulator node runs; for a loop of your own on wall or sim time.
* :func:`simulate`: a whole scripted scenario (inputs over time) in one compiled call; the
  fastest, what ``fourwd-sim simulate`` runs.
* :func:`run_manoeuvre`: reference model, controller and car together on one time line (the
  report's Figure 1 without ROS); what the acceptance metrics use.
"""
from .control.observer import SideSlipObserver
from .control.reference import LinearModel, ReferenceGenerator
from .control.tracking import TrackingController
from .loop.manoeuvres import Manoeuvre, run as run_manoeuvre
from .loop.scenario import load_scenario, parse_scenario, simulate, Trajectory
from .loop.stepping import SteppingSession
from .model.vehicle import diagnostics, f, free_rolling_state
from .solver.integrator import BatchIntegrator, Integrator
from ..errors import FourWDError, InputError, ParameterError
from ..params.controller_gains import ControllerConfig
from ..params.files import default_params, load_params, load_sensors
from ..params.flat_keys import from_flat
from ..params.groups import ReferenceParams, VehicleParams
from ..params.model_params import ModelParams
from ..params.sensor_settings import SensorSuite
from ..params.surfaces import SURFACES, TyreParams

__all__ = ['BatchIntegrator', 'ControllerConfig', 'FourWDError', 'InputError', 'Integrator',
           'LinearModel', 'Manoeuvre', 'ModelParams', 'ParameterError', 'ReferenceGenerator',
           'ReferenceParams', 'SensorSuite', 'SideSlipObserver', 'SteppingSession', 'SURFACES',
           'TrackingController', 'Trajectory', 'TyreParams', 'VehicleParams', 'default_params',
           'diagnostics', 'f', 'free_rolling_state', 'from_flat', 'load_params',
           'load_scenario', 'load_sensors', 'parse_scenario', 'run_manoeuvre', 'simulate']
