"""
Tracking controller (no ROS) for steering and four wheel torques.

It makes the nonlinear car follow x_r = [v_r, beta_r, r_r] (the report's
Figure 1).

Structure, per control period:

1. Longitudinal: total force = m_eff a_demand + rolling resistance
   (feed-forward) + PI on the speed error, m_eff including the wheels' spin
   inertia 4 J_w / r^2.
2. Lateral/yaw: on the chapter 3 model of the *plant* (C = 2 c Fz of the
   surface, Eq. 3.27-3.31), a steady-state feed-forward [delta, M_z] that
   makes (beta_r, r_r) an equilibrium, plus discrete LQR feedback on the
   errors and their integrals, gain-scheduled on speed (scipy's Riccati
   solver on a speed grid). ``steering_mode='torque_only'`` keeps delta = 0
   and uses the yaw moment alone, on r.
3. Friction-aware steering: the front slip angle the command implies,
   delta - beta - r l_f / v, is kept within ``slip_margin`` of the peak slip,
   so steering more never pushes the front tyres past their friction peak.
   Stability: beyond ``max_side_slip`` with beta off its reference (at low
   speed the kinematic side slip alone exceeds it), or as soon as the body
   out-turns the path the measured lateral acceleration allows while beta
   leaves its reference (a friction deficit), tracking is suspended until
   beta is small or back on its reference; the front wheels are aligned
   with their velocity (no front slip angle), and a yaw moment damps the yaw
   rate towards the path's curvature, so a car on a surface that suddenly
   cannot carry the corner slides but does not spin. While sliding, the
   friction actually available is estimated from the measured acceleration,
   and afterwards the yaw-rate target is held to what it can carry (the
   estimate relaxes back slowly).
4. Allocation: total force and yaw moment to the four wheels (left/right
   difference for M_z, front/rear split by static load), each wheel capped by
   the torque limit and the friction left by its lateral force; traction
   control lowers a wheel's cap while its longitudinal slip is beyond
   ``slip_margin`` of the friction peak.
5. Anti-windup (conditional integration) and steering angle and rate limits.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
import math

import numpy as np

from .errors import InputError, ParameterError
from .params import ModelParams, STEERING_MODES
from .reference import LinearModel
from .schema import dataclass_specs, spec_field


@dataclass(frozen=True)
class ControllerConfig:
    """
    Gains and limits (SI); parameters ``controller.<field>`` of the controller node.

    LQR weights are Bryson-style inverse squares of the "acceptable" scales.
    ``steering_mode`` is ``reference.steering_mode`` and ``control_period_s``
    is ``1 / control_rate_hz``: they are node settings, not gains.
    """

    steering_mode: str = 'steer'
    control_period_s: float = 0.01
    speed_kp: float = spec_field(30.0, 'N/(m/s)', 'speed loop proportional gain',
                                 low=0.0, high=1e4, low_open=True)
    speed_ki: float = spec_field(60.0, 'N/m', 'speed loop integral gain',
                                 low=0.0, high=1e4, low_open=True)
    speed_integral_limit: float = spec_field(20.0, 'N', 'speed integrator clamp',
                                             low=1e-3, high=1e4)
    beta_error_scale: float = spec_field(0.03, 'rad', 'LQR: acceptable side-slip error',
                                         low=1e-4, high=1.0)
    yaw_rate_error_scale: float = spec_field(0.05, 'rad/s', 'LQR: acceptable yaw-rate error',
                                             low=1e-4, high=10.0)
    integral_beta_scale: float = spec_field(
        0.05, 'rad s', 'LQR: acceptable integrated side-slip error', low=1e-4, high=10.0)
    integral_yaw_rate_scale: float = spec_field(
        0.02, 'rad', 'LQR: acceptable integrated yaw-rate error', low=1e-4, high=10.0)
    steering_scale: float = spec_field(0.05, 'rad', 'LQR: acceptable steering effort',
                                       low=1e-4, high=1.0)
    yaw_moment_scale: float = spec_field(1.0, 'N m', 'LQR: acceptable yaw-moment effort',
                                         low=1e-4, high=100.0)
    max_steering_rate: float = spec_field(8.0, 'rad/s', 'steering rate limit',
                                          low=1e-3, high=100.0)
    max_side_slip: float = spec_field(
        math.radians(5.0), 'rad', 'stabiliser: |beta| beyond this (off its reference) '
        'suspends tracking', low=1e-3, high=1.0)
    stability_yaw_damping: float = spec_field(
        8.0, '1/s', 'yaw-rate decay asked while stabilising', low=1e-3, high=1e3)
    friction_recovery: float = spec_field(
        0.3, '1/s', 'how fast the friction estimate relaxes upward', low=1e-3, high=1e3)
    slip_margin: float = spec_field(
        0.8, '1', 'traction control and front slip angle: allowed fraction of the peak slip',
        low=0.05, high=1.0)
    friction_margin: float = spec_field(0.9, '1', 'fraction of mu_peak Fz a wheel may use',
                                        low=0.05, high=1.0)
    traction_gain: float = spec_field(20.0, '1/s', 'traction control cap reduction rate '
                                      'per unit excess slip', low=1e-3, high=1e4)
    traction_recovery: float = spec_field(2.0, '1/s', 'traction control cap recovery rate',
                                          low=1e-3, high=1e3)
    deficit_filter_s: float = spec_field(
        0.05, 's', 'friction-deficit detector: low-pass of r - a_y / v', low=1e-3, high=1.0)
    deficit_side_slip: float = spec_field(
        math.radians(1.0), 'rad', 'friction-deficit detector: |beta - beta_r| that confirms it',
        low=1e-4, high=0.5)

    def __post_init__(self) -> None:
        if self.steering_mode not in STEERING_MODES:
            raise InputError(f'steering_mode: expected one of {STEERING_MODES}, '
                             f'got {self.steering_mode!r}')
        if not (math.isfinite(self.control_period_s) and self.control_period_s > 0.0):
            raise InputError(f'control_period_s: must be > 0, got {self.control_period_s!r}')
        for s in CONTROLLER_SPECS:
            try:
                s.check(getattr(self, s.key.partition('.')[2]))
            except ParameterError as exc:
                raise InputError(str(exc)) from None


#: The controller's gains as parameters (``controller.*``).
CONTROLLER_SPECS = dataclass_specs(ControllerConfig, 'controller.')


@dataclass
class ControlOutput:
    """One control period's command and the tracking error it answered."""

    steering_rad: float
    torques_nm: np.ndarray
    error: np.ndarray = field(default_factory=lambda: np.zeros(3))   # v, beta, r


def _discretise(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    from scipy.linalg import expm

    n, m = a.shape[0], b.shape[1]
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = a * dt
    aug[:n, n:] = b * dt
    phi = expm(aug)
    return phi[:n, :n], phi[:n, n:]


class TrackingController:
    """The control law; ``update`` is called once per control period."""

    SPEEDS = np.concatenate([np.linspace(0.5, 5.0, 19), np.linspace(5.5, 25.0, 40)])
    MIN_LATERAL_SPEED = 0.5   # m/s: below it, feed-forward only (1/v model)

    def __init__(self, params: ModelParams, config: ControllerConfig | None = None) -> None:
        self.config = config or ControllerConfig()
        self.set_params(params)
        self.reset()

    # -- set-up -------------------------------------------------------------
    def set_params(self, params: ModelParams) -> None:
        """(Re)build the plant model and the gain schedule for these parameters."""
        self.params = params
        v = params.vehicle
        # the plant's own linear model: one c, static loads (not the reference's)
        plant_params = replace(params, reference=replace(
            params.reference, front_axle_cornering_stiffness=None,
            rear_axle_cornering_stiffness=None))
        self.plant = LinearModel.from_params(plant_params)
        self.radius = np.array([params.front_static_radius] * 2 + [params.rear_static_radius] * 2)
        self.fz = np.array([params.front_wheel_load] * 2 + [params.rear_wheel_load] * 2)
        self.mass_eff = v.mass + float(np.sum(v.wheel_inertia / self.radius ** 2))
        self.rolling_force = v.rolling_resistance * v.mass * v.gravity
        self.front_share = params.front_wheel_load / (params.front_wheel_load
                                                      + params.rear_wheel_load)
        self._schedule()

    def set_config(self, config: ControllerConfig) -> None:
        """Set new gains/modes (rebuilds the schedule)."""
        self.config = config
        self._schedule()
        self.reset()

    def _lateral(self, speed: float) -> tuple[np.ndarray, np.ndarray]:
        """Return A (2x2) and B (2x2: delta, M_z) of the plant at speed."""
        a, b5 = self.plant.lateral_matrices(speed)
        b = np.column_stack([b5[:, 0], [0.0, 1.0 / self.params.vehicle.yaw_inertia]])
        return a, b

    def _schedule(self) -> None:
        from scipy.linalg import solve_discrete_are

        c = self.config
        dt = c.control_period_s
        torque_only = c.steering_mode == 'torque_only'
        gains = []
        for v in self.SPEEDS:
            a, b = self._lateral(float(v))
            if torque_only:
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
        self.gains = np.array(gains)          # (n_speeds, n_inputs, n_states)

    def reset(self) -> None:
        """Clear integrators and filters."""
        self.speed_integral = 0.0
        n = 3 if self.config.steering_mode == 'torque_only' else 4
        self.lat_integral = np.zeros(n - 2)
        self.last_steering = 0.0
        self.traction_scale = np.ones(4)
        self.stabilising = False
        self.mu_estimate = self.params.tyre.peak_mu
        self._prev_v: tuple[float, float] | None = None
        self._a_y: float | None = None
        self._over_rotation = 0.0
        self._last_slip_over = np.zeros(4, dtype=bool)

    # -- the law ------------------------------------------------------------
    def gain(self, speed: float) -> np.ndarray:
        """LQR gain interpolated in speed (clamped to the grid)."""
        v = min(max(speed, self.SPEEDS[0]), self.SPEEDS[-1])
        i = int(np.searchsorted(self.SPEEDS, v) - 1)
        i = min(max(i, 0), len(self.SPEEDS) - 2)
        w = (v - self.SPEEDS[i]) / (self.SPEEDS[i + 1] - self.SPEEDS[i])
        return (1 - w) * self.gains[i] + w * self.gains[i + 1]

    def feed_forward(self, speed: float, beta_r: float, r_r: float) -> tuple[float, float]:
        """[delta, M_z] that make (beta_r, r_r) an equilibrium of the plant model."""
        a, b = self._lateral(max(speed, self.MIN_LATERAL_SPEED))
        x = np.array([beta_r, r_r])
        if self.config.steering_mode == 'torque_only':
            # delta = 0: beta settles where the plant puts it; solve for (beta, M)
            mat = np.column_stack([a[:, 0], b[:, 1]])
            _, m_z = np.linalg.solve(mat, -a[:, 1] * r_r)
            return 0.0, float(m_z)
        delta, m_z = np.linalg.solve(b, -a @ x)
        return float(delta), float(m_z)

    def update(self, ref: np.ndarray, accel_demand: float, vx: float, vy: float,
               yaw_rate: float, omega: np.ndarray, dt: float | None = None) -> ControlOutput:
        """One period: ref = [v_r, beta_r, r_r]; measured vx, vy, r and wheel speeds."""
        c, p = self.config, self.params
        dt = c.control_period_s if dt is None else dt
        vals = (ref[0], ref[1], ref[2], accel_demand, vx, vy, yaw_rate, dt)
        if not all(math.isfinite(float(x)) for x in vals) or not np.all(np.isfinite(omega)):
            raise InputError('controller inputs must be finite')
        v_r, beta_r, r_r = (float(x) for x in ref)
        v = math.hypot(vx, vy)
        beta = math.atan2(vy, vx) if v > 0.1 else 0.0
        a_meas = self._measured_acceleration(vx, vy, yaw_rate, dt)
        # -- longitudinal ---------------------------------------------------
        # the speed error on the signed speed: a car rolling backwards (vx < 0) is slower
        # than one at rest, so braking toward v_r = 0 never drives it further backwards
        e_v = v_r - math.copysign(v, vx)
        if v_r <= 0.0:
            # held at standstill: braking wound the integral negative, and what is left of it
            # would drive the stopped car backwards; the proportional term holds it
            self.speed_integral = max(self.speed_integral, 0.0)
        a_ff = accel_demand if (v_r > 0.0 or accel_demand > 0.0) else 0.0
        force = (self.mass_eff * a_ff + math.copysign(self.rolling_force, v_r) * (v_r > 0.05)
                 + c.speed_kp * e_v + self.speed_integral)
        # -- lateral --------------------------------------------------------
        lf = p.vehicle.cog_to_front_axle
        lateral_ok = v > self.MIN_LATERAL_SPEED
        # Friction deficit: the body turns faster than the path it can curve
        # (r > a_y / v, i.e. d(beta)/dt pushes |beta| up) and beta has left
        # its reference. A car that grips does this only briefly; a road that
        # can no longer carry the corner does it at once, well before beta
        # reaches max_side_slip. The deficit lowers the friction estimate and,
        # when the controller steers, starts the stabiliser (in torque-only
        # mode the stabiliser cannot steer and waits for max_side_slip).
        deficit = False
        if a_meas is not None and v > 1.0 and self._a_y is not None:
            over = (yaw_rate - self._a_y / v) * math.copysign(1.0, yaw_rate)
            self._over_rotation += min(dt / c.deficit_filter_s, 1.0) * (over - self._over_rotation)
            deficit = (self._over_rotation > 0.3 * abs(yaw_rate) + 0.1
                       and abs(beta - beta_r) > c.deficit_side_slip)
        early = deficit and c.steering_mode != 'torque_only'
        # |beta| beyond max_side_slip counts only where beta is also off its
        # reference: at low speed and large steering the kinematic side slip
        # alone exceeds it. Leaving: beta small, or back on its reference
        # (with hysteresis), and no deficit.
        e_beta_abs = abs(beta - beta_r)
        if lateral_ok and ((abs(beta) > c.max_side_slip and e_beta_abs > c.deficit_side_slip)
                           or early):
            if not self.stabilising:
                self.lat_integral[:] = 0.0
            self.stabilising = True
        elif self.stabilising and (not lateral_ok or (not early and (
                abs(beta) < 0.5 * c.max_side_slip
                or e_beta_abs < 0.5 * c.deficit_side_slip))):
            self.stabilising = False
            self.lat_integral[:] = 0.0
        stabilising = self.stabilising
        sliding = stabilising or deficit or bool(np.any(self._last_slip_over))
        mu_peak = p.tyre.peak_mu
        if sliding and a_meas is not None:
            # what the road gave while sliding is what it has
            self.mu_estimate = min(self.mu_estimate,
                                   max(a_meas / p.vehicle.gravity, 0.02 * mu_peak))
        else:
            self.mu_estimate = min(self.mu_estimate + c.friction_recovery * dt, mu_peak)
        r_cap = 0.9 * self.mu_estimate * p.vehicle.gravity / max(v, self.MIN_LATERAL_SPEED)
        if abs(r_r) > r_cap:
            beta_r *= r_cap / abs(r_r)
            r_r = math.copysign(r_cap, r_r)
        front_align = beta + yaw_rate * lf / max(v, self.MIN_LATERAL_SPEED)
        alpha_max = c.slip_margin * p.tyre.peak_slip
        lat_scale = min(max((v - 0.2) / (self.MIN_LATERAL_SPEED - 0.2), 0.0), 1.0)
        e_beta, e_r = beta - beta_r, yaw_rate - r_r
        if stabilising:
            delta_cmd = 0.0 if c.steering_mode == 'torque_only' else front_align
            # the path's curvature r = a_y / v, with a_y bounded by the friction seen
            a_y = 0.0 if self._a_y is None else self._a_y
            a_lim = self.mu_estimate * p.vehicle.gravity
            r_path = min(max(a_y, -a_lim), a_lim) / max(v, 0.5)
            m_z = -p.vehicle.yaw_inertia * c.stability_yaw_damping * (yaw_rate - r_path)
            force = min(force, 0.0) if v_r >= v else force   # no drive while sliding
        else:
            delta_ff, m_ff = self.feed_forward(v, beta_r, r_r)
            k = self.gain(v)
            if c.steering_mode == 'torque_only':
                z = np.array([e_beta, e_r, self.lat_integral[0]])
                delta_cmd, m_z = 0.0, m_ff + lat_scale * float(-(k @ z)[0])
            else:
                z = np.array([e_beta, e_r, self.lat_integral[0], self.lat_integral[1]])
                u_fb = -(k @ z)
                delta_cmd = delta_ff + lat_scale * float(u_fb[0])
                m_z = m_ff + lat_scale * float(u_fb[1])
        # steering limits: front slip angle below the friction peak, angle, rate
        steer_sat = False
        if lateral_ok and c.steering_mode != 'torque_only':
            lo, hi = front_align - alpha_max, front_align + alpha_max
            steer_sat = not lo <= delta_cmd <= hi
            delta_cmd = min(max(delta_cmd, lo), hi)
        lim = p.vehicle.max_steering_angle
        steer_sat = steer_sat or abs(delta_cmd) > lim
        delta_cmd = min(max(delta_cmd, -lim), lim)
        step = c.max_steering_rate * dt
        delta_cmd = min(max(delta_cmd, self.last_steering - step), self.last_steering + step)
        self.last_steering = delta_cmd
        # -- allocation -----------------------------------------------------
        torques, sat = self._allocate(force, m_z, v, yaw_rate, vx, vy, omega, delta_cmd, dt)
        # -- integrators with anti-windup (conditional integration) --------
        if not (sat['force'] and math.copysign(1.0, e_v) == math.copysign(1.0, force)):
            self.speed_integral = min(max(self.speed_integral + c.speed_ki * e_v * dt,
                                          -c.speed_integral_limit), c.speed_integral_limit)
        if lat_scale > 0.0 and not stabilising and not (steer_sat or sat['moment']):
            if c.steering_mode == 'torque_only':
                self.lat_integral[0] += e_r * dt
            else:
                self.lat_integral[0] += e_beta * dt
                self.lat_integral[1] += e_r * dt
        return ControlOutput(delta_cmd, torques,
                             np.array([v_r - v, beta_r - beta, r_r - yaw_rate]))

    def _measured_acceleration(self, vx: float, vy: float, r: float, dt: float) -> float | None:
        """Estimate |a| of the CoG from consecutive body velocities (None at first)."""
        prev, self._prev_v = self._prev_v, (vx, vy)
        if prev is None or dt <= 0.0:
            return None
        ax = (vx - prev[0]) / dt - r * vy
        ay = (vy - prev[1]) / dt + r * vx
        self._a_y = ay
        return math.hypot(ax, ay)

    def _allocate(self, force: float, m_z: float, v: float, yaw_rate: float, vx: float,
                  vy: float, omega: np.ndarray, delta: float, dt: float):
        c, p = self.config, self.params
        half_w = p.vehicle.half_track
        side = np.array([-1.0, 1.0, -1.0, 1.0])            # FL, FR, RL, RR: left -, right +
        share = np.array([self.front_share] * 2 + [1 - self.front_share] * 2)
        f_side = 0.5 * force + side * m_z / (2.0 * half_w)  # per side: F/2 -+ M/w
        f = f_side * share
        # friction left after the lateral force each wheel needs (a_y = v r)
        mu = p.tyre.peak_mu
        a_y = abs(v * yaw_rate)
        lat_use = min(a_y / (mu * p.vehicle.gravity), 0.99)
        f_cap = c.friction_margin * mu * self.fz * math.sqrt(1.0 - lat_use ** 2)
        # traction control: longitudinal slip of each wheel vs the peak
        s_peak = p.tyre.peak_slip
        lf, lr = p.vehicle.cog_to_front_axle, p.vehicle.cog_to_rear_axle
        px = np.array([lf, lf, -lr, -lr])
        py = np.array([half_w, -half_w, half_w, -half_w])
        vbx = vx - yaw_rate * py
        vby = vy + yaw_rate * px
        cd, sd = math.cos(delta), math.sin(delta)
        vxw = np.where([True, True, False, False], vbx * cd + vby * sd, vbx)
        v_roll = omega * self.radius
        denom = np.maximum(np.maximum(np.abs(vxw), np.abs(v_roll)), 0.5)
        slip = (v_roll - vxw) / denom                       # > 0 driving, < 0 braking
        excess = np.abs(slip) - c.slip_margin * s_peak
        pushing = np.sign(slip) == np.sign(f)
        over = (excess > 0.0) & pushing
        self._last_slip_over = np.abs(slip) > s_peak
        self.traction_scale = np.where(
            over, np.maximum(self.traction_scale - c.traction_gain * dt * excess / s_peak, 0.05),
            np.minimum(self.traction_scale + c.traction_recovery * dt, 1.0))
        cap = np.minimum(p.vehicle.max_wheel_torque / self.radius, f_cap) * self.traction_scale
        f_lim = np.clip(f, -cap, cap)
        clipped = np.abs(f) > cap + 1e-12
        sat = {'force': bool(np.any(clipped)),
               'moment': bool(np.any(clipped & (np.sign(f) == np.sign(side * m_z))))}
        return f_lim * self.radius, sat
