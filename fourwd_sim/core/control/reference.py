"""
Linearised single-track-like reference model of report chapter 3.

States ``[v, beta, r]`` (m/s, rad, rad/s); inputs ``[delta, Fx_FL, Fx_FR,
Fx_RL, Fx_RR]`` (rad, N). Note: the report orders the forces FR, FL, RR, RL
(Eq. 3.30-3.31); this module keeps the project-wide order FL, FR, RL, RR.

With axle cornering stiffnesses C_f = 2 c Fz_f and C_r = 2 c Fz_r (Eq.
3.22-3.28), Eq. 3.27-3.28 are the classical linear bicycle model. With one c
for both axles and static loads Fz_f l_f = Fz_r l_r, so C_r l_r - C_f l_f = 0:
the printed reference model is exactly neutral-steer, whatever the geometry.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
import math

import numpy as np

from .torque_only import torque_only_map, TorqueOnlyMap
from ...errors import InputError
from ...params.model_params import ModelParams

# Indices of the linear state and input.
V, BETA, R = 0, 1, 2
U_DELTA, U_FX_FL, U_FX_FR, U_FX_RL, U_FX_RR = 0, 1, 2, 3, 4

MIN_SPEED_M_S = 0.05  # the linear model has 1/v terms; below this it is undefined
#: The largest share of the peak friction the controller and the torque-vectoring limit let
#: the lateral force take: beyond it no longitudinal force would be left at all.
MAX_LATERAL_SHARE = 0.99


def longitudinal_share_left(lateral_share: float) -> float:
    """
    Share of the peak friction left for longitudinal force (friction circle), 0-1.

    ``lateral_share`` is the lateral force over mu Fz (|a_y| / (mu g) for the car); it is
    clipped at :data:`MAX_LATERAL_SHARE`.
    """
    lat = min(lateral_share, MAX_LATERAL_SHARE)
    return math.sqrt(1.0 - lat * lat)


@dataclass(frozen=True)
class SteadyState:
    """Steady cornering of the linear model (Eq. 3.27-3.28 with zero derivatives)."""

    beta_rad: float
    yaw_rate_rad_s: float
    alpha_front_rad: float   # Eq. 3.8-3.9
    alpha_rear_rad: float    # Eq. 3.10-3.11


@dataclass(frozen=True)
class LinearModel:
    """Chapter 3 model; stiffnesses in N/rad, lengths in m, SI otherwise."""

    mass: float
    yaw_inertia: float
    cog_to_front_axle: float
    cog_to_rear_axle: float
    track_width: float
    front_axle_cornering_stiffness: float
    rear_axle_cornering_stiffness: float

    @classmethod
    def from_params(cls, p: ModelParams) -> 'LinearModel':
        """Build the reference model of a car (stiffnesses explicit or 2 c Fz)."""
        v = p.vehicle
        return cls(v.mass, v.yaw_inertia, v.cog_to_front_axle, v.cog_to_rear_axle,
                   v.track_width, p.front_axle_cornering_stiffness,
                   p.rear_axle_cornering_stiffness)

    @classmethod
    def of_plant(cls, p: ModelParams) -> 'LinearModel':
        """
        Build the chapter 3 model of the car itself: C = 2 c Fz at the static loads.

        The reference may use other axle stiffnesses (``reference.*_cornering_stiffness``,
        a softer reference car); the controller and the torque-vectoring limit model the
        plant, so they ignore those.
        """
        return cls.from_params(replace(p, reference=replace(
            p.reference, front_axle_cornering_stiffness=None,
            rear_axle_cornering_stiffness=None)))

    @staticmethod
    def _speed(v: float) -> float:
        if not (math.isfinite(v) and abs(v) >= MIN_SPEED_M_S):
            raise InputError(
                f'speed_m_s: the linear model needs |v| >= {MIN_SPEED_M_S} m/s, got {v!r}')
        return float(v)

    def lateral_matrices(self, speed_m_s: float) -> tuple[np.ndarray, np.ndarray]:
        """
        Return A (2x2) and B (2x5) of Eq. 3.31 for x = [beta, r].

        Deviation: the printed A22 lacks the 1/v that Eq. 3.28 has; it is
        restored here: A22 = -(C_r l_r^2 + C_f l_f^2) / (J_z v).
        """
        v = self._speed(speed_m_s)
        m, jz = self.mass, self.yaw_inertia
        lf, lr = self.cog_to_front_axle, self.cog_to_rear_axle
        cf, cr = self.front_axle_cornering_stiffness, self.rear_axle_cornering_stiffness
        a = np.array([
            [-(cf + cr) / (m * v), -1.0 + (cr * lr - cf * lf) / (m * v * v)],
            [(cr * lr - cf * lf) / jz, -(cr * lr * lr + cf * lf * lf) / (jz * v)],
        ])
        k = self.track_width / (2.0 * jz)
        b = np.array([
            [cf / (m * v), 0.0, 0.0, 0.0, 0.0],
            [cf * lf / jz, -k, k, -k, k],       # FL, FR, RL, RR
        ])
        return a, b

    def matrices(self, speed_m_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Return A (3x3) and B (3x5) for x = [v, beta, r] (Eq. 3.29-3.31)."""
        a2, b2 = self.lateral_matrices(speed_m_s)
        a = np.zeros((3, 3))
        b = np.zeros((3, 5))
        a[1:, 1:] = a2
        b[1:, :] = b2
        b[V, U_FX_FL:] = 1.0 / self.mass                 # Eq. 3.30
        return a, b

    def steady_state(self, speed_m_s: float, steering_angle_rad: float) -> SteadyState:
        """beta, r (A x = -B delta) and the axle slip angles of Eq. 3.8-3.11."""
        if not math.isfinite(steering_angle_rad):
            raise InputError(f'steering_angle_rad: must be finite, got {steering_angle_rad!r}')
        a, b = self.lateral_matrices(speed_m_s)
        beta, r = np.linalg.solve(a, -b[:, U_DELTA] * steering_angle_rad)
        v = speed_m_s
        alpha_f = steering_angle_rad - beta - r * self.cog_to_front_axle / v
        alpha_r = -beta + r * self.cog_to_rear_axle / v
        return SteadyState(float(beta), float(r), float(alpha_f), float(alpha_r))

    @property
    def understeer_gradient(self) -> float:
        """K = m (C_r l_r - C_f l_f) / (C_f C_r L), rad/(m/s^2); 0 = neutral."""
        lf, lr = self.cog_to_front_axle, self.cog_to_rear_axle
        cf, cr = self.front_axle_cornering_stiffness, self.rear_axle_cornering_stiffness
        return self.mass * (cr * lr - cf * lf) / (cf * cr * (lf + lr))


def with_understeer(lin: LinearModel, understeer_gradient: float) -> LinearModel:
    """
    Soften the front axle so that the understeer gradient is at least K.

    K = m (C_r l_r - C_f l_f) / (C_f C_r L) (rad per m/s^2 of lateral
    acceleration). Solving for C_f keeps the rear axle and gives
    C_f = m C_r l_r / (m l_f + K C_r L), positive for every K >= 0.
    """
    if not (math.isfinite(understeer_gradient) and understeer_gradient >= 0.0):
        raise InputError(f'understeer_gradient: must be >= 0, got {understeer_gradient!r}')
    if understeer_gradient == 0.0:
        return lin
    m, lf, lr = lin.mass, lin.cog_to_front_axle, lin.cog_to_rear_axle
    cr = lin.rear_axle_cornering_stiffness
    if lin.understeer_gradient >= understeer_gradient:
        return lin
    k = understeer_gradient
    cf = m * cr * lr / (m * lf + k * cr * (lf + lr))
    return replace(lin, front_axle_cornering_stiffness=cf)


def zoh_2x2(a: np.ndarray, b: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the exact zero-order-hold discretisation of x' = A x + b u (A 2x2) over dt_s.

    Phi = e^{A dt} in closed form (Cayley-Hamilton, M = A dt, s = tr M / 2, q^2 = |s^2 -
    det M|): real eigenvalues l1,2 = s +- q give (e^l1 (M - l2 I) - e^l2 (M - l1 I)) /
    (2 q) (no cosh of a stiff mode to overflow), complex ones e^s (cos q I + sin(q)/q (M -
    s I)); a double eigenvalue the series. Gamma = A^-1 (Phi - I) b. scipy's expm of the
    augmented 3x3 matrix gives the same to rounding (tested) at about a hundredth of the
    cost, which was most of a reference step.
    """
    m = a * dt_s
    s = 0.5 * (m[0, 0] + m[1, 1])
    det = m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0]
    disc = s * s - det
    q = math.sqrt(abs(disc))
    eye = np.eye(2)
    if q < 1e-6:                                  # series: both branches agree there
        phi = math.exp(s) * ((1.0 + disc / 2.0) * eye + (1.0 + disc / 6.0) * (m - s * eye))
    elif disc > 0.0:
        l1, l2 = s + q, s - q
        phi = (math.exp(l1) * (m - l2 * eye) - math.exp(l2) * (m - l1 * eye)) / (2.0 * q)
    else:
        phi = math.exp(s) * (math.cos(q) * eye + math.sin(q) / q * (m - s * eye))
    det_a = a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]
    if abs(det_a) * dt_s * dt_s < 1e-12:          # (nearly) singular A: the general way
        from scipy.linalg import expm

        aug = np.zeros((3, 3))
        aug[:2, :2] = m
        aug[:2, 2] = b * dt_s
        full = expm(aug)
        return full[:2, :2], full[:2, 2]
    rhs = (phi - eye) @ b
    gamma = np.array([a[1, 1] * rhs[0] - a[0, 1] * rhs[1],
                      -a[1, 0] * rhs[0] + a[0, 0] * rhs[1]]) / det_a
    return phi, gamma


class ReferenceGenerator:
    """
    x_r = [v_r, beta_r, r_r] from the driver's steering and acceleration demand.

    v_r integrates the demand (never below 0). beta_r, r_r follow Eq. 3.27-3.28
    of the understeering model, discretised exactly (zero-order hold) at each
    step's speed. Below ``MIN_DYNAMIC_SPEED_M_S`` the 1/v terms make no sense;
    there beta_r, r_r take their steady values, r scaled with v. The result is
    bounded to what the surface can give: |v_r r_r| <= margin mu_peak g and
    |beta_r| <= max_side_slip, each bound scaling beta_r and r_r together so
    that they stay a steady pair.
    """

    MIN_DYNAMIC_SPEED_M_S = 0.5

    def __init__(self, params: ModelParams, initial_speed_m_s: float = 0.0) -> None:
        self.set_params(params)
        self.initial_speed_m_s = initial_speed_m_s
        self.state = np.zeros(3)
        self.reset()

    def reset(self, speed_m_s: float | None = None) -> None:
        """Back to straight driving at ``initial_speed_m_s`` (read now), or at ``speed_m_s``."""
        speed = self.initial_speed_m_s if speed_m_s is None else speed_m_s
        self.state[:] = (max(float(speed), 0.0), 0.0, 0.0)

    def set_params(self, params: ModelParams) -> None:
        """Rebuild from parameters (e.g. a new surface changes c and mu_peak)."""
        self.params = params
        self.model = with_understeer(LinearModel.from_params(params),
                                     params.reference.understeer_gradient)
        self.max_lateral_accel = (params.reference.friction_margin * params.tyre.peak_mu
                                  * params.vehicle.gravity)
        self.max_side_slip = params.reference.max_side_slip
        self.torque_only = params.reference.steering_mode == 'torque_only'
        # the nonlinear car's own limit, not a linear estimate: 0.7 of that held the
        # reference to 40 % of what the car can do (0.356 against 0.876 rad/s, 3 m/s dry)
        self._torque_only_map = torque_only_map(params) if self.torque_only else None
        self.torque_only_margin = params.reference.torque_only_margin
        self._rear_axle_load = 2.0 * params.rear_wheel_load      # N

    @property
    def torque_only_map(self) -> TorqueOnlyMap | None:
        """Return the nonlinear torque-only limit in use (None: steering mode)."""
        return self._torque_only_map

    def steady(self, speed_m_s: float, steering_rad: float) -> tuple[float, float]:
        """Return the bounded steady state (beta_r, r_r) at a speed and steering."""
        v = max(speed_m_s, 0.0)
        vd = max(v, self.MIN_DYNAMIC_SPEED_M_S)
        ss = self.model.steady_state(vd, steering_rad)
        beta, r = ss.beta_rad, ss.yaw_rate_rad_s * (v / vd)
        return self._bound(v, beta, r)

    def _bound(self, v: float, beta: float, r: float) -> tuple[float, float]:
        r_max = self.max_lateral_accel / max(v, 1e-3)
        if self._torque_only_map is not None:
            r_max = min(r_max, self.torque_only_margin * self._torque_only_map.limit(v))
        if abs(r) > r_max:
            # keep (beta, r) a steady pair of the linear model: at a given
            # speed beta_ss is proportional to r_ss, so scale both
            beta *= r_max / abs(r)
            r = math.copysign(r_max, r)
        if abs(beta) > self.max_side_slip:
            # the same for the side-slip bound: clamping beta alone would ask
            # for a (beta, r) pair the car cannot hold (at low speed and
            # large steering the kinematic side slip exceeds the bound), and
            # the controller would fight it with the yaw moment
            r *= self.max_side_slip / abs(beta)
            beta = math.copysign(self.max_side_slip, beta)
        return beta, r

    def step(self, dt_s: float, steering_rad: float, accel_m_s2: float) -> np.ndarray:
        """Advance by dt_s with held inputs; returns the new [v_r, beta_r, r_r]."""
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise InputError(f'dt_s: must be > 0, got {dt_s!r}')
        for name, val in (('steering_rad', steering_rad), ('accel_m_s2', accel_m_s2)):
            if not math.isfinite(val):
                raise InputError(f'{name}: must be finite, got {val!r}')
        v0 = float(self.state[V])
        v1 = max(v0 + accel_m_s2 * dt_s, 0.0)            # Eq. 3.26 with Fx = m a_x
        vm = 0.5 * (v0 + v1)
        if vm < self.MIN_DYNAMIC_SPEED_M_S:
            beta, r = self.steady(v1, steering_rad)
        else:
            a, b = self.model.lateral_matrices(vm)
            phi, gamma = zoh_2x2(a, b[:, U_DELTA], dt_s)
            xb = phi @ self.state[1:] + gamma * steering_rad
            beta, r = self._bound(v1, float(xb[0]), float(xb[1]))
        self.state[:] = (v1, beta, r)
        return self.output()

    def output(self) -> np.ndarray:
        """
        Return the published x_r = [v_r, beta_r, r_r]: the state, beta_r as the car has it.

        Deviation: Eq. 3.27-3.28 give the rear axle its linear stiffness C_r at any
        lateral acceleration, so towards the limit beta_r is a side slip the car cannot
        have (at 0.8 of the grip, with the rear axle's force on the Burckhardt curve, the
        front would need more than its own peak). beta_r is shifted by the difference
        between the rear slip angle the rear axle's steady force m a_y l_f / L (a_y =
        v_r r_r) needs on the tyre law and on its linear part 2 c Fz_r: none in the
        linear range, the chapter 3 model there; the state itself stays the linear one.
        """
        v, beta, r = (float(q) for q in self.state)
        return np.array([v, beta - self._rear_nonlinearity(v, r), r])

    def _rear_nonlinearity(self, v: float, r: float) -> float:
        """Rear slip angle (rad) on the tyre law less its linear one, for steady a_y = v r."""
        if v < self.MIN_DYNAMIC_SPEED_M_S or r == 0.0:
            return 0.0
        m, lf, lr = self.model.mass, self.model.cog_to_front_axle, self.model.cog_to_rear_axle
        force = m * v * abs(r) * lf / (lf + lr)
        fz = self._rear_axle_load
        tyre = self.params.tyre
        mu = min(force / fz, tyre.peak_mu * (1.0 - 1e-9))
        # the slip of that friction on the rising side of the curve (bisection: mu(s)
        # increases on [0, peak_slip]); sin(alpha) = s for a free-rolling wheel
        lo, hi = 0.0, tyre.peak_slip
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            if tyre.mu(mid) < mu:
                lo = mid
            else:
                hi = mid
        alpha = math.asin(0.5 * (lo + hi))
        linear = force / (tyre.initial_slope * fz)   # the same tyre's linear law: 0 there
        return math.copysign(alpha - linear, r)
