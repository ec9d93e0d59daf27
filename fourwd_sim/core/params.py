"""
Model parameters: frozen dataclasses with their schema, validation, kernel arrays.

Keys (SI units throughout): ``vehicle.*``, ``tyre.*`` and ``reference.*``; each
is defined once, on its dataclass field (:func:`~fourwd_sim.core.schema.spec_field`).
Parameters files are read by :mod:`fourwd_sim.core.paramfile`. The flat
``float64`` array (``P_*``) is what the compiled kernels read.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
import math
from typing import Any, Iterable, Mapping

import numpy as np

from .errors import ParameterError
from .schema import by_key, dataclass_specs, DOUBLE, Spec, spec_field, STRING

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


#: Valid values of ``reference.steering_mode`` (read by the reference model and the controller).
STEERING_MODES = ('steer', 'torque_only')

#: Tyre keys of a parameters file: a Table 2 surface, or an explicit curve.
TYRE_SPECS = (
    Spec('tyre.surface', STRING, 'dry_asphalt', '',
         'Table 2 surface (changeable at run time); ignored when tyre.c1, c2, c3 are given',
         choices=tuple(SURFACES)),
    Spec('tyre.c1', DOUBLE, None, '1', 'Burckhardt c1 (Eq. 2.23; give c1, c2, c3 together)',
         low=0.0, high=2.0, low_open=True),
    Spec('tyre.c2', DOUBLE, None, '1', 'Burckhardt c2 (Eq. 2.23)', low=5.0, high=500.0),
    Spec('tyre.c3', DOUBLE, None, '1', 'Burckhardt c3 (Eq. 2.23)', low=0.0, high=1.0),
)


@dataclass(frozen=True)
class VehicleParams:
    """
    Rigid-body and wheel parameters of the car (all SI); the defaults are the default car.

    The report gives no numbers; the defaults are F1TENTH-class 1:10 values.
    ``track_width`` is the report's "l_w", which the report calls the
    wheelbase but uses as the track width (Eq. 2.6-2.10). Each range is the
    envelope the integrator is tested for (``test_envelope``).
    """

    mass: float = spec_field(3.5, 'kg', 'vehicle mass m', low=0.5, high=20.0)
    yaw_inertia: float = spec_field(0.047, 'kg m^2', 'yaw moment of inertia J_z',
                                    low=1e-3, high=5.0)
    cog_to_front_axle: float = spec_field(0.16, 'm', 'l_f, CoG to front axle', low=0.01, high=1.0)
    cog_to_rear_axle: float = spec_field(0.17, 'm', 'l_r, CoG to rear axle', low=0.01, high=1.0)
    track_width: float = spec_field(0.24, 'm', "track width (the report's l_w)",
                                    low=0.05, high=1.0)
    wheel_radius: float = spec_field(0.05, 'm', 'unloaded wheel radius r_0', low=0.01, high=0.2)
    tyre_vertical_stiffness: float = spec_field(2e4, 'N/m', 'tyre vertical stiffness k_w',
                                                low=1e3, high=1e7)
    wheel_inertia: float = spec_field(1e-4, 'kg m^2', 'wheel spin inertia J_w (per wheel)',
                                      low=1e-5, high=1e-2)
    gravity: float = spec_field(GRAVITY_M_S2, 'm/s^2', 'gravitational acceleration g',
                                low=1.0, high=30.0)
    max_steering_angle: float = spec_field(
        0.4, 'rad', 'steering commands are clamped to +-this (.inf: no limit)',
        low=0.0, high=math.pi / 2, low_open=True, allow_inf=True)
    max_wheel_torque: float = spec_field(
        0.6, 'N m', 'per-wheel torque commands are clamped to +-this (.inf: no limit)',
        low=0.0, high=20.0, low_open=True, allow_inf=True)
    rolling_resistance: float = spec_field(0.015, '1', 'rolling resistance coefficient f_r '
                                           '(wheel torque -f_r Fz r_stat)', low=0.0, high=0.1)
    low_speed_regularisation: float = spec_field(
        0.5, 'm/s', 'below this speed the slip is regularised (standstill)',
        low=0.1, high=2.0)

    @property
    def wheelbase(self) -> float:
        """L = l_f + l_r, m."""
        return self.cog_to_front_axle + self.cog_to_rear_axle

    @property
    def half_track(self) -> float:
        """Half the track width (the report's l_w / 2), m."""
        return 0.5 * self.track_width

    def wheel_positions(self) -> np.ndarray:
        """(4, 2) x, y of the wheel centres from the CoG (FL, FR, RL, RR), m; Eq. 2.7-2.10."""
        h, lf, lr = self.half_track, self.cog_to_front_axle, self.cog_to_rear_axle
        return np.array([[lf, h], [lf, -h], [-lr, h], [-lr, -h]])


@dataclass(frozen=True)
class ReferenceParams:
    """
    Chapter 3 reference model settings.

    Axle cornering stiffnesses (N/rad) default to 2 c Fz of the axle, with
    c = dmu/ds at 0 of the current surface, as the report derives them.
    """

    front_axle_cornering_stiffness: float | None = spec_field(
        None, 'N/rad', 'C_f of the reference model (unset: 2 c Fz_f of the surface)',
        low=0.0, high=1e7, low_open=True, kind=DOUBLE)
    rear_axle_cornering_stiffness: float | None = spec_field(
        None, 'N/rad', 'C_r of the reference model (unset: 2 c Fz_r of the surface)',
        low=0.0, high=1e7, low_open=True, kind=DOUBLE)
    # The printed model is exactly neutral (K = 0); the reference is made
    # understeering by design: r_r = v delta / (L + K v^2).
    understeer_gradient: float = spec_field(
        0.005, 'rad/(m/s^2)', 'understeer gradient K of the reference (0: the printed, '
        'neutral-steer model)', low=0.0, high=1.0)
    friction_margin: float = spec_field(
        0.85, '1', 'fraction of mu_peak g the reference may ask for (|v_r r_r|)',
        low=0.05, high=1.0)
    max_side_slip: float = spec_field(math.radians(6.0), 'rad', 'bound on |beta_r|',
                                      low=1e-3, high=math.pi / 4)
    steering_mode: str = spec_field(
        'steer', '', 'steer: steering and torque vectoring; torque_only: steering held at 0, '
        'the car turns by wheel torques alone (the reference is bounded to match)',
        choices=STEERING_MODES)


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
        p[P_HALF_TRACK] = v.half_track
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


VEHICLE_SPECS = dataclass_specs(VehicleParams, 'vehicle.')
#: Valid J_z / (m l_f l_r) (the tested envelope; checked across keys).
DYNAMIC_INDEX_RANGE = (0.1, 10.0)
#: Smallest J_w / (m_wheel r_0^2), m_wheel = the heaviest static wheel load / g
#: (the default car: 0.046; the tested envelope's edge).
MIN_WHEEL_INERTIA_RATIO = 2e-3
REFERENCE_SPECS = dataclass_specs(ReferenceParams, 'reference.')
#: Every key of the car model (what the CLI reads and every node declares).
MODEL_SPECS: tuple[Spec, ...] = VEHICLE_SPECS + TYRE_SPECS + REFERENCE_SPECS


def validate(p: ModelParams) -> None:
    """Raise :class:`ParameterError` naming the first invalid key (ranges: the schema)."""
    for group, specs in ((p.vehicle, VEHICLE_SPECS), (p.reference, REFERENCE_SPECS)):
        for s in specs:
            s.check(getattr(group, s.key.partition('.')[2]))
    v, t = p.vehicle, p.tyre
    if not v.wheelbase >= 0.05:
        raise ParameterError(
            'vehicle.cog_to_front_axle + vehicle.cog_to_rear_axle: must be >= 0.05, '
            f'got {v.wheelbase!r}')
    # J_z / (m l_f l_r), the dynamic index (cars: 0.5..1.2): far outside it the
    # yaw mode is so fast against the tyre forces that no tested car is there
    index = v.yaw_inertia / (v.mass * v.cog_to_front_axle * v.cog_to_rear_axle)
    if not DYNAMIC_INDEX_RANGE[0] <= index <= DYNAMIC_INDEX_RANGE[1]:
        raise ParameterError(
            f'vehicle.yaw_inertia: J_z / (m l_f l_r) = {index:.3g} is outside '
            f'{list(DYNAMIC_INDEX_RANGE)} (yaw_inertia {v.yaw_inertia!r} kg m^2 against mass '
            f'{v.mass!r} kg and lever arms {v.cog_to_front_axle!r}, {v.cog_to_rear_axle!r} m)')
    # J_w against the heaviest wheel's share of the mass times r_0^2: a wheel far
    # lighter than that makes the wheel-spin mode too stiff for the tested steps
    fz_max = v.mass * v.gravity * max(v.cog_to_front_axle, v.cog_to_rear_axle) / (
        2.0 * v.wheelbase)
    ratio = v.wheel_inertia / (fz_max / v.gravity * v.wheel_radius ** 2)
    if ratio < MIN_WHEEL_INERTIA_RATIO:
        raise ParameterError(
            f'vehicle.wheel_inertia: J_w / (m_wheel r_0^2) = {ratio:.3g} is below '
            f'{MIN_WHEEL_INERTIA_RATIO} (wheel_inertia {v.wheel_inertia!r} kg m^2 against '
            f'wheel_radius {v.wheel_radius!r} m and a wheel load of {fz_max:.4g} N)')
    for s, value in zip(TYRE_SPECS[1:], (t.c1, t.c2, t.c3)):
        s.check(value)
    if t.initial_slope <= 0.0:
        raise ParameterError(
            f'tyre.c1*tyre.c2 - tyre.c3: initial slope must be > 0, got {t.initial_slope!r}')
    fz = v.mass * v.gravity * max(v.cog_to_front_axle, v.cog_to_rear_axle) / (2.0 * v.wheelbase)
    if fz / v.tyre_vertical_stiffness >= 0.5 * v.wheel_radius:
        raise ParameterError(
            'vehicle.tyre_vertical_stiffness: static tyre deflection '
            f'{fz / v.tyre_vertical_stiffness:.4g} m is more than half of '
            f'vehicle.wheel_radius {v.wheel_radius!r} m')


# ---------------------------------------------------------------------------
# Flat dotted keys <-> dataclasses (the form of ROS 2 parameters).

_MODEL = by_key(MODEL_SPECS)
MODEL_PREFIXES = ('vehicle.', 'tyre.', 'reference.')


def from_flat(values: Mapping[str, Any]) -> ModelParams:
    """
    Build :class:`ModelParams` from dotted keys (``vehicle.mass`` ...).

    Keys outside ``vehicle.``, ``tyre.`` and ``reference.`` are ignored (they
    belong to the nodes); unknown keys inside them are an error, so a typo in
    a parameters file is never silently dropped. Absent keys take the
    schema's default (the default car); ``None`` means absent.
    """
    groups: dict[str, dict[str, Any]] = {'vehicle': {}, 'reference': {}, 'tyre': {}}
    for key, value in values.items():
        if not key.startswith(MODEL_PREFIXES):
            continue
        spec = _MODEL.get(key)
        if spec is None:
            raise ParameterError(f'{key}: unknown parameter{did_you_mean(key, _MODEL)}')
        if value is None:
            continue
        group, _, name = key.partition('.')
        groups[group][name] = spec.check(value)
    tyre = groups['tyre']
    explicit = [k for k in ('c1', 'c2', 'c3') if k in tyre]
    if explicit:
        if len(explicit) != 3:
            lacking = sorted({'c1', 'c2', 'c3'} - set(explicit))[0]
            raise ParameterError(f'tyre.{lacking}: missing (give all of c1, c2, c3)')
        t = TyreParams(tyre['c1'], tyre['c2'], tyre['c3'], 'custom')
    else:
        t = surface(tyre.get('surface', _MODEL['tyre.surface'].default))
    return ModelParams(VehicleParams(**groups['vehicle']), t,
                       ReferenceParams(**groups['reference']))


def to_flat(p: ModelParams) -> dict[str, Any]:
    """Inverse of :func:`from_flat` (``None`` left out; a Table 2 curve by its name)."""
    out: dict[str, Any] = {}
    for group, specs in ((p.vehicle, VEHICLE_SPECS), (p.reference, REFERENCE_SPECS)):
        for s in specs:
            value = getattr(group, s.key.partition('.')[2])
            if value is not None:
                out[s.key] = value
    if SURFACES.get(p.tyre.surface) == p.tyre:
        out['tyre.surface'] = p.tyre.surface
    else:
        out['tyre.c1'], out['tyre.c2'], out['tyre.c3'] = p.tyre.c1, p.tyre.c2, p.tyre.c3
    return out


def did_you_mean(key: str, known: Iterable[str]) -> str:
    """`` (did you mean 'x'?)`` for the closest known key, or ''."""
    import difflib

    close = difflib.get_close_matches(key, list(known), n=1, cutoff=0.6)
    return f" (did you mean '{close[0]}'?)" if close else ''


def parameters_yaml(params: ModelParams) -> str:
    """Return the flat keys of a car as YAML (``key: value`` lines; what bags carry)."""
    import yaml

    return yaml.safe_dump(to_flat(params), sort_keys=False)


def params_from_yaml(text: str, where: str = 'parameters') -> ModelParams:
    """Return the car of :func:`parameters_yaml` text (validated like every file)."""
    import yaml

    try:
        flat = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ParameterError(f'{where}: not YAML ({str(exc).splitlines()[0]})') from None
    if not isinstance(flat, dict):
        raise ParameterError(f'{where}: expected key: value lines')
    return from_flat(flat)
