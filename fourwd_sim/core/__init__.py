"""
The physics core: tyre, vehicle, integrator, reference model, controller.

Pure numpy/scipy/numba; importing it never loads rclpy.
"""
from .errors import FourWDError, InputError, ParameterError
from .paramfile import default_params, load_params
from .params import from_flat, ModelParams, ReferenceParams, SURFACES, TyreParams, VehicleParams

__all__ = ['FourWDError', 'InputError', 'ParameterError', 'SURFACES', 'ModelParams',
           'ReferenceParams', 'TyreParams', 'VehicleParams', 'default_params', 'from_flat',
           'load_params']
