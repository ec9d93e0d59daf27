"""
Model parameters: frozen dataclasses, the parameters-file loader, kernel arrays.

The flat ``float64`` array is what the compiled kernels read.

Keys are the ones of ``config/model_car.yaml`` (SI units throughout):
``vehicle.*``, ``tyre.*`` and ``reference.*``.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields, MISSING, replace
import math
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .errors import ParameterError

GRAVITY_M_S2 = 9.81


@dataclass(frozen=True)
class TyreParams:
    """Burckhardt friction curve mu(s) = c1 (1 - exp(-c2 s)) - c3 s (Eq. 2.23)."""

    c1: float
    c2: float
    c3: float
    surface: str = 'custom'

    @property
    def initial_slope(self) -> float:
        """Return c = dmu/ds at s = 0 (chapter 3's "c")."""
        return self.c1 * self.c2 - self.c3

    @property
    def peak_slip(self) -> float:
        """Resultant slip of the friction peak (dmu/ds = 0), clipped to [0, 1]."""
        if self.c3 <= 0.0:
            return 1.0
        s = math.log(self.c1 * self.c2 / self.c3) / self.c2
        return min(max(s, 0.0), 1.0)

    @property
    def peak_mu(self) -> float:
        """Friction coefficient at :attr:`peak_slip`."""
        return self.mu(self.peak_slip)

    def mu(self, slip: float) -> float:
        """Evaluate the bounded friction law of :mod:`fourwd_sim.core.tyre` at one slip."""
        s = min(max(slip, 0.0), 1.0)
        return max(self.c1 * (1.0 - math.exp(-self.c2 * s)) - self.c3 * s, 0.0)


# Table 2 of the report. Two entries are misprinted there and are given here
# as Burckhardt published them (Kiencke & Nielsen, Automotive Control Systems):
# concrete c3 is printed ".05373" (read 0.05373) but is 0.5373, and snow c1 is
# printed 0.11946 but is 0.1946.
SURFACES: dict[str, TyreParams] = {
    'dry_asphalt': TyreParams(1.2801, 23.99, 0.52, 'dry_asphalt'),
    'wet_asphalt': TyreParams(0.857, 33.822, 0.347, 'wet_asphalt'),
    'dry_concrete': TyreParams(1.1973, 25.168, 0.5373, 'dry_concrete'),
    'dry_cobblestones': TyreParams(1.3713, 6.4565, 0.6691, 'dry_cobblestones'),
    'wet_cobblestones': TyreParams(0.4004, 33.708, 0.1204, 'wet_cobblestones'),
    'snow': TyreParams(0.1946, 94.129, 0.0646, 'snow'),
    'ice': TyreParams(0.05, 306.39, 0.0, 'ice'),
}


def surface(name: str) -> TyreParams:
    """Look up a Table 2 surface by name; raises :class:`ParameterError`."""
    try:
        return SURFACES[name]
    except KeyError:
        raise ParameterError(
            f"tyre.surface: unknown surface {name!r}; known: {', '.join(SURFACES)}"
        ) from None


@dataclass(frozen=True)
class VehicleParams:
    """
    Rigid-body and wheel parameters of the car (all SI).

    The report gives no numbers; the defaults of ``config/model_car.yaml`` are
    F1TENTH-class 1:10 values. ``track_width`` is the report's "l_w", which the
    report calls the wheelbase but uses as the track width (Eq. 2.6-2.10).
    Optional extras (``max_*``, ``rolling_resistance``) are off by default.
    """

    mass: float                    # kg
    yaw_inertia: float             # kg m^2 (J_z)
    cog_to_front_axle: float       # m (l_f)
    cog_to_rear_axle: float        # m (l_r)
    track_width: float             # m (l_w)
    wheel_radius: float            # m, unloaded (r_0)
    tyre_vertical_stiffness: float  # N/m (k_w)
    wheel_inertia: float           # kg m^2 (J_w)
    gravity: float = GRAVITY_M_S2  # m/s^2
    max_steering_angle: float = math.inf   # rad, commands are clamped to it
    max_wheel_torque: float = math.inf     # N m, commands are clamped to it
    rolling_resistance: float = 0.0        # 1, f_r: wheel torque -f_r Fz r_stat
    low_speed_regularisation: float = 0.5  # m/s, below it slip is regularised

    @property
    def wheelbase(self) -> float:
        """L = l_f + l_r, m."""
        return self.cog_to_front_axle + self.cog_to_rear_axle


@dataclass(frozen=True)
class ReferenceParams:
    """
    Chapter 3 reference model settings.

    Axle cornering stiffnesses (N/rad) default to 2 c Fz of the axle, with
    c = dmu/ds at 0 of the current surface, as the report derives them.
    """

    front_axle_cornering_stiffness: float | None = None
    rear_axle_cornering_stiffness: float | None = None
    # rad/(m/s^2). The printed model is exactly neutral (K = 0); the
    # reference is made understeering by design: r_r = v delta / (L + K v^2).
    understeer_gradient: float = 0.005
    friction_margin: float = 0.85      # fraction of mu_peak g the reference may use
    max_side_slip: float = math.radians(6.0)  # rad, bound on beta_r
    # "torque_only": bound r_r to what torque vectoring with delta = 0 can hold
    steering_mode: str = 'steer'


@dataclass(frozen=True)
class ModelParams:
    """Everything the core needs: vehicle, tyre and reference settings."""

    vehicle: VehicleParams
    tyre: TyreParams = field(default_factory=lambda: SURFACES['dry_asphalt'])
    reference: ReferenceParams = field(default_factory=ReferenceParams)

    def __post_init__(self) -> None:
        validate(self)

    # Static loads (the report's assumption: no load transfer).
    @property
    def front_wheel_load(self) -> float:
        """Fz per front wheel, N: m g l_r / (2 L)."""
        v = self.vehicle
        return v.mass * v.gravity * v.cog_to_rear_axle / (2.0 * v.wheelbase)

    @property
    def rear_wheel_load(self) -> float:
        """Fz per rear wheel, N: m g l_f / (2 L)."""
        v = self.vehicle
        return v.mass * v.gravity * v.cog_to_front_axle / (2.0 * v.wheelbase)

    @property
    def front_static_radius(self) -> float:
        """r_stat = r_0 - Fz / k_w of a front wheel, m (Eq. 2.12)."""
        v = self.vehicle
        return v.wheel_radius - self.front_wheel_load / v.tyre_vertical_stiffness

    @property
    def rear_static_radius(self) -> float:
        """r_stat of a rear wheel, m (Eq. 2.12)."""
        v = self.vehicle
        return v.wheel_radius - self.rear_wheel_load / v.tyre_vertical_stiffness

    @property
    def front_axle_cornering_stiffness(self) -> float:
        """C_f, N/rad: explicit value or 2 c Fz_f."""
        c = self.reference.front_axle_cornering_stiffness
        return c if c is not None else 2.0 * self.tyre.initial_slope * self.front_wheel_load

    @property
    def rear_axle_cornering_stiffness(self) -> float:
        """C_r, N/rad: explicit value or 2 c Fz_r."""
        c = self.reference.rear_axle_cornering_stiffness
        return c if c is not None else 2.0 * self.tyre.initial_slope * self.rear_wheel_load

    def with_surface(self, name: str) -> 'ModelParams':
        """Return the same car on another Table 2 surface."""
        return replace(self, tyre=surface(name))

    def to_array(self) -> np.ndarray:
        """Return the flat parameter vector of the compiled kernels (see ``P_*``)."""
        v, t = self.vehicle, self.tyre
        p = np.zeros(NP, dtype=np.float64)
        p[P_MASS] = v.mass
        p[P_JZ] = v.yaw_inertia
        p[P_LF] = v.cog_to_front_axle
        p[P_LR] = v.cog_to_rear_axle
        p[P_HALF_TRACK] = 0.5 * v.track_width
        p[P_JW] = v.wheel_inertia
        p[P_C1], p[P_C2], p[P_C3] = t.c1, t.c2, t.c3
        p[P_FZ_F] = self.front_wheel_load
        p[P_FZ_R] = self.rear_wheel_load
        p[P_RSTAT_F] = self.front_static_radius
        p[P_RSTAT_R] = self.rear_static_radius
        p[P_V_REG] = v.low_speed_regularisation
        p[P_ROLL] = v.rolling_resistance
        return p


# Indices of the flat parameter vector read by the kernels.
P_MASS, P_JZ, P_LF, P_LR, P_HALF_TRACK, P_JW = 0, 1, 2, 3, 4, 5
P_C1, P_C2, P_C3 = 6, 7, 8
P_FZ_F, P_FZ_R, P_RSTAT_F, P_RSTAT_R = 9, 10, 11, 12
P_V_REG, P_ROLL = 13, 14
NP = 15


def _check(key: str, value: float, *, low: float | None = None, high: float | None = None,
           low_open: bool = True, allow_inf: bool = False) -> None:
    if not (math.isfinite(value) or (allow_inf and value == math.inf)):
        raise ParameterError(f'{key}: must be finite, got {value!r}')
    if low is not None and (value <= low if low_open else value < low):
        rel = '>' if low_open else '>='
        raise ParameterError(f'{key}: must be {rel} {low}, got {value!r}')
    if high is not None and value > high:
        raise ParameterError(f'{key}: must be <= {high}, got {value!r}')


def validate(p: ModelParams) -> None:
    """Raise :class:`ParameterError` naming the first invalid key."""
    v, t, r = p.vehicle, p.tyre, p.reference
    _check('vehicle.mass', v.mass, low=0.0)
    _check('vehicle.yaw_inertia', v.yaw_inertia, low=0.0)
    _check('vehicle.cog_to_front_axle', v.cog_to_front_axle, low=0.0, low_open=False)
    _check('vehicle.cog_to_rear_axle', v.cog_to_rear_axle, low=0.0, low_open=False)
    if not v.wheelbase > 0.0:
        raise ParameterError(
            'vehicle.cog_to_front_axle + vehicle.cog_to_rear_axle: must be > 0, '
            f'got {v.wheelbase!r}')
    _check('vehicle.track_width', v.track_width, low=0.0)
    _check('vehicle.wheel_radius', v.wheel_radius, low=0.0)
    _check('vehicle.tyre_vertical_stiffness', v.tyre_vertical_stiffness, low=0.0)
    _check('vehicle.wheel_inertia', v.wheel_inertia, low=0.0)
    _check('vehicle.gravity', v.gravity, low=0.0)
    if math.isfinite(v.max_steering_angle):
        _check('vehicle.max_steering_angle', v.max_steering_angle, low=0.0, high=math.pi / 2)
    elif v.max_steering_angle != math.inf:
        raise ParameterError(
            f'vehicle.max_steering_angle: must be > 0, got {v.max_steering_angle!r}')
    _check('vehicle.max_wheel_torque', v.max_wheel_torque, low=0.0, allow_inf=True)
    _check('vehicle.rolling_resistance', v.rolling_resistance, low=0.0, high=0.5,
           low_open=False)
    _check('vehicle.low_speed_regularisation', v.low_speed_regularisation, low=0.0, high=5.0)
    _check('tyre.c1', t.c1, low=0.0)
    _check('tyre.c2', t.c2, low=0.0)
    _check('tyre.c3', t.c3, low=0.0, low_open=False)
    if t.initial_slope <= 0.0:
        raise ParameterError(
            f'tyre.c1*tyre.c2 - tyre.c3: initial slope must be > 0, got {t.initial_slope!r}')
    fz = max(v.mass * v.gravity * max(v.cog_to_front_axle, v.cog_to_rear_axle)
             / (2.0 * v.wheelbase), 0.0)
    if fz / v.tyre_vertical_stiffness >= 0.5 * v.wheel_radius:
        raise ParameterError(
            'vehicle.tyre_vertical_stiffness: static tyre deflection '
            f'{fz / v.tyre_vertical_stiffness:.4g} m is more than half of '
            f'vehicle.wheel_radius {v.wheel_radius!r} m')
    for key, c in (('reference.front_axle_cornering_stiffness',
                    r.front_axle_cornering_stiffness),
                   ('reference.rear_axle_cornering_stiffness',
                    r.rear_axle_cornering_stiffness)):
        if c is not None:
            _check(key, c, low=0.0)
    _check('reference.understeer_gradient', r.understeer_gradient, low=0.0, high=1.0,
           low_open=False)
    _check('reference.friction_margin', r.friction_margin, low=0.0, high=1.0)
    _check('reference.max_side_slip', r.max_side_slip, low=0.0, high=math.pi / 4)
    if r.steering_mode not in ('steer', 'torque_only'):
        raise ParameterError(f"reference.steering_mode: expected 'steer' or 'torque_only', "
                             f'got {r.steering_mode!r}')


# ---------------------------------------------------------------------------
# Flat dotted keys <-> dataclasses (the form of ROS 2 parameters).

_VEHICLE_KEYS = {f.name for f in fields(VehicleParams)}
_REFERENCE_KEYS = {f.name for f in fields(ReferenceParams)}
_TYRE_KEYS = {'surface', 'c1', 'c2', 'c3'}
MODEL_PREFIXES = ('vehicle.', 'tyre.', 'reference.')


def _number(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(f'{key}: must be a number, got {value!r}')
    return float(value)


def from_flat(values: Mapping[str, Any]) -> ModelParams:
    """
    Build :class:`ModelParams` from dotted keys (``vehicle.mass`` ...).

    Keys outside ``vehicle.``, ``tyre.`` and ``reference.`` are ignored (they
    belong to the nodes); unknown keys inside them are an error, so a typo in
    a parameters file is never silently dropped.
    """
    veh: dict[str, float] = {}
    ref: dict[str, Any] = {}
    tyre: dict[str, Any] = {}
    for key, value in values.items():
        group, _, name = key.partition('.')
        if group == 'vehicle':
            if name not in _VEHICLE_KEYS:
                raise ParameterError(f'{key}: unknown parameter')
            veh[name] = _number(key, value)
        elif group == 'reference':
            if name not in _REFERENCE_KEYS:
                raise ParameterError(f'{key}: unknown parameter')
            if name == 'steering_mode':
                if not isinstance(value, str):
                    raise ParameterError(f'{key}: must be a string, got {value!r}')
                ref[name] = value
            else:
                ref[name] = _number(key, value)
        elif group == 'tyre':
            if name not in _TYRE_KEYS:
                raise ParameterError(f'{key}: unknown parameter')
            tyre[name] = value if name == 'surface' else _number(key, value)
    missing = [f.name for f in fields(VehicleParams)
               if f.default is MISSING and f.name not in veh]
    if missing:
        raise ParameterError(f'vehicle.{missing[0]}: missing (required)')
    explicit = [k for k in ('c1', 'c2', 'c3') if k in tyre]
    if explicit:
        if len(explicit) != 3:
            lacking = sorted({'c1', 'c2', 'c3'} - set(explicit))[0]
            raise ParameterError(f'tyre.{lacking}: missing (give all of c1, c2, c3)')
        t = TyreParams(tyre['c1'], tyre['c2'], tyre['c3'], str(tyre.get('surface', 'custom')))
    else:
        name = tyre.get('surface', 'dry_asphalt')
        if not isinstance(name, str):
            raise ParameterError(f'tyre.surface: must be a string, got {name!r}')
        t = surface(name)
    return ModelParams(VehicleParams(**veh), t, ReferenceParams(**ref))


def to_flat(p: ModelParams) -> dict[str, Any]:
    """Inverse of :func:`from_flat` (infinite extras and ``None`` left out)."""
    out: dict[str, Any] = {}
    for f in fields(VehicleParams):
        value = getattr(p.vehicle, f.name)
        if value != math.inf:
            out[f'vehicle.{f.name}'] = value
    out['tyre.surface'] = p.tyre.surface
    out['tyre.c1'], out['tyre.c2'], out['tyre.c3'] = p.tyre.c1, p.tyre.c2, p.tyre.c3
    for f in fields(ReferenceParams):
        value = getattr(p.reference, f.name)
        if value is not None:
            out[f'reference.{f.name}'] = value
    return out


def _flatten(prefix: str, tree: Mapping[str, Any], out: dict[str, Any]) -> None:
    for k, v in tree.items():
        key = f'{prefix}{k}'
        if isinstance(v, Mapping):
            _flatten(key + '.', v, out)
        else:
            out[key] = v


def read_params_file(path: str | Path, node_name: str | None = None) -> dict[str, Any]:
    """
    Read a ROS 2 parameters file into flat dotted keys.

    The wildcard section ``/**`` is read first, then the section of
    ``node_name`` (if given) on top, as ``--params-file`` does for a node.
    """
    import yaml

    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ParameterError(f'{path}: cannot read parameters file ({exc.strerror})') from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ParameterError(f'{path}: not valid YAML ({str(exc).splitlines()[0]})') from None
    if not isinstance(doc, dict):
        raise ParameterError(f'{path}: expected a mapping of node sections with ros__parameters')
    flat: dict[str, Any] = {}
    sections = ['/**'] + ([node_name, '/' + node_name] if node_name else [])
    found = False
    for name in sections:
        sec = doc.get(name)
        if sec is None:
            continue
        if not isinstance(sec, dict) or not isinstance(sec.get('ros__parameters'), dict):
            raise ParameterError(f'{path}: section {name!r} has no ros__parameters mapping')
        _flatten('', sec['ros__parameters'], flat)
        found = True
    if not found:
        raise ParameterError(f"{path}: no '/**' section with ros__parameters")
    return flat


def load_params(path: str | Path, overrides: Mapping[str, Any] | None = None) -> ModelParams:
    """Load :class:`ModelParams` from a ROS 2 parameters file."""
    flat = read_params_file(path)
    if overrides:
        flat.update(overrides)
    try:
        return from_flat(flat)
    except ParameterError as exc:
        raise ParameterError(f'{path}: {exc}') from None


def default_params_path() -> Path:
    """Return the path of ``config/model_car.yaml`` (share dir or source tree)."""
    from .. import config_path

    return config_path('model_car.yaml')


def default_params() -> ModelParams:
    """Load the default 1:10 car of ``config/model_car.yaml``."""
    return load_params(default_params_path())
