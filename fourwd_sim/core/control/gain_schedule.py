"""
The tracking controller's lateral law on the plant's linear model, scheduled on speed.

On the chapter 3 model of the *plant* (C = 2 c Fz of the surface, Eq. 3.27-3.31): the
steady-state feed-forward [delta, M_z] that makes (beta_r, r_r) an equilibrium, and the
discrete LQR gains on the errors and their integrals, from scipy's Riccati solver on a
speed grid and interpolated in between. ``torque_only`` keeps delta = 0 and uses the yaw
moment alone, on r.
"""
from __future__ import annotations

import math

import numpy as np

from .reference import LinearModel
from ...params.controller_gains import ControllerConfig
from ...params.surfaces import TyreParams

#: Speeds of the gain grid, m/s.
SPEEDS = np.concatenate([np.linspace(0.5, 5.0, 19), np.linspace(5.5, 25.0, 40)])
#: Below this speed (m/s) the 1/v model is evaluated at this speed.
MIN_LATERAL_SPEED = 0.5


def secant_ratio(tyre: TyreParams, slip_angle_rad: float) -> float:
    """
    Return F_y / (C alpha) of the tyre law at a free-rolling slip angle (1 at 0).

    The resultant slip of a free-rolling wheel is sin(alpha) (Eq. 2.21); beyond the
    friction peak the ratio is held at the peak's (more angle gives no more force there,
    and a smaller ratio would only ask for more of it).
    """
    s = min(abs(math.sin(slip_angle_rad)), tyre.peak_slip)
    if s < 1e-6:
        return 1.0
    return tyre.mu(s) / (tyre.initial_slope * s)


def _discretise(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    from scipy.linalg import expm

    n, m = a.shape[0], b.shape[1]
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = a * dt
    aug[:n, n:] = b * dt
    phi = expm(aug)
    return phi[:n, :n], phi[:n, n:]


class GainSchedule:
    """LQR gains of the lateral law on a speed grid, rebuilt only when an input changed."""

    SPEEDS = SPEEDS

    def __init__(self) -> None:
        self._key: tuple | None = None
        self.builds = 0
        self.gains = np.zeros((0, 0, 0))     # (n_speeds, n_inputs, n_states)
        self.plant: LinearModel | None = None
        self.yaw_inertia = 0.0
        self.torque_only = False

    def update(self, plant: LinearModel, yaw_inertia_kg_m2: float, torque_only: bool,
               config: ControllerConfig) -> None:
        """Use this plant and these weights; the Riccati solves run only if they changed."""
        c = config
        key = (plant, yaw_inertia_kg_m2, torque_only, c.control_period_s,
               c.beta_error_scale, c.yaw_rate_error_scale, c.integral_beta_scale,
               c.integral_yaw_rate_scale, c.steering_scale, c.yaw_moment_scale)
        self.plant, self.yaw_inertia, self.torque_only = plant, yaw_inertia_kg_m2, torque_only
        if key == self._key:
            return
        self._key = key
        self.builds += 1
        self.gains = self._build(c)

    def lateral(self, speed_m_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Return A (2x2) and B (2x2: delta, M_z) of the plant at speed, x = [beta, r]."""
        assert self.plant is not None
        a, b5 = self.plant.lateral_matrices(speed_m_s)
        b = np.column_stack([b5[:, 0], [0.0, 1.0 / self.yaw_inertia]])
        return a, b

    def _build(self, c: ControllerConfig) -> np.ndarray:
        from scipy.linalg import solve_discrete_are

        dt = c.control_period_s
        gains = []
        for v in SPEEDS:
            a, b = self.lateral(float(v))
            if self.torque_only:
                b = b[:, 1:]
                # states [e_beta, e_r, int e_r]
                aa = np.zeros((3, 3))
                aa[:2, :2] = a
                aa[2, 1] = 1.0
                bb = np.vstack([b, [[0.0]]])
                q = np.diag([1 / c.beta_error_scale ** 2 * 0.01, 1 / c.yaw_rate_error_scale ** 2,
                             1 / c.integral_yaw_rate_scale ** 2])
                r = np.diag([1 / c.yaw_moment_scale ** 2])
            else:
                aa = np.zeros((4, 4))
                aa[:2, :2] = a
                aa[2, 0] = 1.0
                aa[3, 1] = 1.0
                bb = np.vstack([b, np.zeros((2, 2))])
                q = np.diag([1 / c.beta_error_scale ** 2, 1 / c.yaw_rate_error_scale ** 2,
                             1 / c.integral_beta_scale ** 2, 1 / c.integral_yaw_rate_scale ** 2])
                r = np.diag([1 / c.steering_scale ** 2, 1 / c.yaw_moment_scale ** 2])
            ad, bd = _discretise(aa, bb, dt)
            p = solve_discrete_are(ad, bd, q, r)
            k = np.linalg.solve(r + bd.T @ p @ bd, bd.T @ p @ ad)
            gains.append(k)
        return np.array(gains)

    def gain(self, speed_m_s: float) -> np.ndarray:
        """LQR gain interpolated in speed (clamped to the grid)."""
        v = min(max(speed_m_s, SPEEDS[0]), SPEEDS[-1])
        i = int(np.searchsorted(SPEEDS, v) - 1)
        i = min(max(i, 0), len(SPEEDS) - 2)
        w = (v - SPEEDS[i]) / (SPEEDS[i + 1] - SPEEDS[i])
        return (1 - w) * self.gains[i] + w * self.gains[i + 1]

    def torque_only_steady(self, speed_m_s: float, r_r: float) -> tuple[float, float]:
        """
        [beta (rad), M_z (N m)] of the plant turning at r_r with delta = 0.

        One lateral input: the yaw moment sets r, and beta settles where the plant puts it.
        """
        a, b = self.lateral(max(speed_m_s, MIN_LATERAL_SPEED))
        mat = np.column_stack([a[:, 0], b[:, 1]])
        beta, m_z = np.linalg.solve(mat, -a[:, 1] * r_r)
        return float(beta), float(m_z)

    def feed_forward(self, speed_m_s: float, beta_r: float, r_r: float,
                     rates: tuple[float, float] = (0.0, 0.0),
                     tyre: TyreParams | None = None) -> tuple[float, float]:
        """
        [delta (rad), M_z (N m)] that give the plant (beta_r, r_r) and their ``rates``.

        ``rates`` (d beta_r/dt, rad/s; d r_r/dt, rad/s^2): the reference's own motion, so
        that a transient is not answered late (B u = x_r' - A x_r). With ``tyre`` each
        axle's cornering stiffness is its secant on that tyre law at the slip angle the
        state asks of it (:func:`secant_ratio`): towards the limit the linear model's
        axles give more force per slip angle than the tyres do, and a feed-forward on it
        fell short exactly where a lane change needs it (at 0.8 of the grip the side slip
        was tracked worse than with no controller, ``test_controller_at_the_limit``).
        """
        if self.torque_only:
            return 0.0, self.torque_only_steady(speed_m_s, r_r)[1]
        assert self.plant is not None
        v = max(speed_m_s, MIN_LATERAL_SPEED)
        q = self.plant
        lf, lr = q.cog_to_front_axle, q.cog_to_rear_axle
        x = np.array([beta_r, r_r])
        xd = np.array(rates)
        s_r = 1.0 if tyre is None else secant_ratio(tyre, lr * r_r / v - beta_r)
        s_f = 1.0
        delta = m_z = 0.0
        for _ in range(1 if tyre is None else 3):   # the front's angle needs delta
            a, b = self._lateral_scaled(v, s_f, s_r)
            delta, m_z = np.linalg.solve(b, xd - a @ x)
            if tyre is not None:
                s_f = secant_ratio(tyre, delta - beta_r - lf * r_r / v)
        return float(delta), float(m_z)

    def _lateral_scaled(self, v: float, s_f: float, s_r: float) -> tuple[np.ndarray, np.ndarray]:
        """Return A, B (delta, M_z) of the plant with its axle stiffnesses scaled by s_f, s_r."""
        assert self.plant is not None
        q = self.plant
        m, jz = q.mass, self.yaw_inertia
        lf, lr = q.cog_to_front_axle, q.cog_to_rear_axle
        cf = q.front_axle_cornering_stiffness * s_f
        cr = q.rear_axle_cornering_stiffness * s_r
        a = np.array([[-(cf + cr) / (m * v), -1.0 + (cr * lr - cf * lf) / (m * v * v)],
                      [(cr * lr - cf * lf) / jz, -(cr * lr * lr + cf * lf * lf) / (jz * v)]])
        b = np.array([[cf / (m * v), 0.0], [cf * lf / jz, 1.0 / jz]])
        return a, b
