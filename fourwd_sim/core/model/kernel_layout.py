"""
The flat ``float64`` parameter vector the compiled kernels read, and its indices.

The kernels take numbers, not dataclasses: :func:`param_array` packs a car, ``P_*`` name
each slot (:func:`fourwd_sim.core.model.vehicle.param_tuple` unpacks them in this order).
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from ...params.model_params import ModelParams

# Indices of the flat parameter vector read by the kernels.
P_MASS, P_JZ, P_LF, P_LR, P_HALF_TRACK, P_JW = 0, 1, 2, 3, 4, 5
P_C1, P_C2, P_C3 = 6, 7, 8
P_FZ_F, P_FZ_R, P_RSTAT_F, P_RSTAT_R = 9, 10, 11, 12
P_V_REG, P_ROLL = 13, 14
P_COG_H, P_ROLL_SHARE_F = 15, 16          # load transfer (h = 0: static loads)
P_STALL, P_NO_LOAD_SPEED, P_MAX_POWER = 17, 18, 19   # motor envelope (inf: none)
NP = 20
#: The slots in order (param_tuple unpacks them by position).
SLOTS = (P_MASS, P_JZ, P_LF, P_LR, P_HALF_TRACK, P_JW, P_C1, P_C2, P_C3, P_FZ_F, P_FZ_R,
         P_RSTAT_F, P_RSTAT_R, P_V_REG, P_ROLL, P_COG_H, P_ROLL_SHARE_F, P_STALL,
         P_NO_LOAD_SPEED, P_MAX_POWER)
assert SLOTS == tuple(range(NP)), 'the P_* slots are 0 .. NP - 1 in order'


def param_array(p: 'ModelParams') -> np.ndarray:
    """Return the kernels' parameter vector of a car (the ``P_*`` slots)."""
    v, t = p.vehicle, p.tyre
    out = np.zeros(NP, dtype=np.float64)
    out[P_MASS] = v.mass
    out[P_JZ] = v.yaw_inertia
    out[P_LF] = v.cog_to_front_axle
    out[P_LR] = v.cog_to_rear_axle
    out[P_HALF_TRACK] = v.half_track
    out[P_JW] = v.wheel_inertia
    out[P_C1], out[P_C2], out[P_C3] = t.c1, t.c2, t.c3
    out[P_FZ_F] = p.front_wheel_load
    out[P_FZ_R] = p.rear_wheel_load
    out[P_RSTAT_F] = p.front_static_radius
    out[P_RSTAT_R] = p.rear_static_radius
    out[P_V_REG] = v.low_speed_regularisation
    out[P_ROLL] = v.rolling_resistance
    out[P_COG_H] = v.cog_height
    out[P_ROLL_SHARE_F] = v.roll_stiffness_front_share
    out[P_STALL] = p.motor.stall_torque
    out[P_NO_LOAD_SPEED] = p.motor.no_load_speed
    out[P_MAX_POWER] = p.motor.max_power
    return out
