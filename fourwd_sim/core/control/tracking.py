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

from dataclasses import dataclass, field
import math

import numpy as np

from .allocation import TractionAllocator
from .gain_schedule import GainSchedule, MIN_LATERAL_SPEED
from .leads import ActuatorLeads
from .reference import LinearModel
from .torque_only import torque_only_map, TorqueOnlyMap
from ..model.vehicle import speed_and_side_slip
from ...errors import InputError
from ...params.controller_gains import ControllerConfig
from ...params.model_params import ModelParams


@dataclass
class ControlOutput:
    """One control period's command and the tracking error it answered."""

    steering_rad: float
    torques_nm: np.ndarray
    error: np.ndarray = field(default_factory=lambda: np.zeros(3))   # v, beta, r


class TrackingController:
    """The control law; ``update`` is called once per control period."""

    MIN_LATERAL_SPEED = MIN_LATERAL_SPEED   # m/s: below it, feed-forward only (1/v model)
    #: The friction estimate probes upward while the car delivers this much of what it allows.
    PROBE_DELIVERED = 0.99
    #: Low-pass (s) of the measured |a| the probe compares: sensor noise must not push it.
    PROBE_FILTER_S = 0.3
    #: Low-pass (s) of the reference's rates fed forward: a bounded reference (the friction
    #: bound clamps r_r) moves in corners a period long, and a raw difference swung the
    #: steering command from +0.3 to -0.4 rad on snow.
    RATE_FILTER_S = 0.03
    LATERAL_BLEND_START = 0.2  # m/s: the lateral feedback fades in from here to MIN_LATERAL_SPEED

    def __init__(self, params: ModelParams, config: ControllerConfig | None = None) -> None:
        self.config = config or ControllerConfig()
        self.schedule = GainSchedule()
        self.allocator = TractionAllocator(params, self.config)
        self.leads = ActuatorLeads(params, self.config)
        self.set_params(params)
        self.reset()

    # -- set-up -------------------------------------------------------------
    @property
    def steering_mode(self) -> str:
        """``reference.steering_mode`` of the car: 'steer' or 'torque_only'."""
        return self.params.reference.steering_mode

    @property
    def gains(self) -> np.ndarray:
        """LQR gains on :data:`gain_schedule.SPEEDS`, (n_speeds, n_inputs, n_states)."""
        return self.schedule.gains

    @property
    def schedule_builds(self) -> int:
        """How often the gain schedule was built (the Riccati solves ran)."""
        return self.schedule.builds

    def set_params(self, params: ModelParams) -> None:
        """(Re)build the plant model and the gain schedule for these parameters."""
        mode_changed = hasattr(self, 'params') and params.reference.steering_mode != \
            self.steering_mode
        self.params = params
        v = params.vehicle
        self.plant = LinearModel.of_plant(params)
        radius = np.array(params.static_radii)
        self.mass_eff = v.mass + float(np.sum(v.wheel_inertia / radius ** 2))
        self.rolling_force = v.rolling_resistance * v.mass * v.gravity
        self.allocator.set_params(params)
        self.leads.params = params
        self._torque_only_map = torque_only_map(params) \
            if params.reference.steering_mode == 'torque_only' else None
        self._schedule()
        if mode_changed:
            self.reset()     # the lateral integrators differ between the modes

    @property
    def torque_only_map(self) -> TorqueOnlyMap | None:
        """Return the nonlinear torque-only map of the feed-forward (None: steering mode)."""
        return self._torque_only_map

    def set_config(self, config: ControllerConfig) -> None:
        """Set new gains/modes (rebuilds the schedule)."""
        self.config = config
        self.allocator.config = config
        self.leads.config = config
        self._schedule()
        self.reset()

    def _schedule(self) -> None:
        self.schedule.update(self.plant, self.params.vehicle.yaw_inertia,
                             self.steering_mode == 'torque_only', self.config)

    def reset(self) -> None:
        """Clear integrators and filters."""
        self.speed_integral = 0.0
        n = 3 if self.steering_mode == 'torque_only' else 4
        self.lat_integral = np.zeros(n - 2)
        self.last_steering = 0.0
        self.leads.reset()
        self.allocator.reset()
        self.stabilising = False
        self.mu_estimate = self.params.tyre.peak_mu
        self._prev_v: tuple[float, float] | None = None
        self._a_y: float | None = None
        self._over_rotation = 0.0
        self._beta_r_prev: float | None = None
        self._ref_prev: tuple[float, float] | None = None   # (beta_r, r_r) of the last law
        self._rates = (0.0, 0.0)          # their low-passed rates, rad/s and rad/s^2
        self._held = False
        self._a_probe: float | None = None     # |a| low-passed for the friction probe, m/s^2
        self._torques = np.zeros(4)            # the last period's torques, N m

    # -- the law ------------------------------------------------------------
    def gain(self, speed: float) -> np.ndarray:
        """LQR gain interpolated in speed (clamped to the grid)."""
        return self.schedule.gain(speed)

    def feed_forward(self, speed: float, beta_r: float, r_r: float) -> tuple[float, float]:
        """[delta, M_z] that make (beta_r, r_r) an equilibrium of the plant model."""
        return self.schedule.feed_forward(speed, beta_r, r_r)

    def update(self, ref: np.ndarray, accel_demand: float, vx: float, vy: float,
               yaw_rate: float, omega: np.ndarray, dt: float | None = None,
               accel: tuple[float, float] | None = None) -> ControlOutput:
        """
        One period: ref = [v_r, beta_r, r_r]; measured vx, vy, r and wheel speeds.

        ``accel``: the body acceleration (a_x, a_y), m/s^2, where an accelerometer measures
        it (the car on sensors): the friction-deficit detector, the friction estimate and
        the stabiliser's path read it. Without it they difference the velocities, which
        an observer's estimate does not survive (its side slip lags at a reversal).
        """
        c = self.config
        dt = c.control_period_s if dt is None else dt
        vals = (ref[0], ref[1], ref[2], accel_demand, vx, vy, yaw_rate, dt)
        if not all(math.isfinite(float(x)) for x in vals) or not np.all(np.isfinite(omega)):
            raise InputError('controller inputs must be finite')
        v_r, beta_r, r_r = (float(x) for x in ref)
        v, beta = speed_and_side_slip(vx, vy)
        if self.steering_mode == 'torque_only':
            # one lateral input, one target: beta is where the plant puts it at r_r, not the
            # steered reference's (tracking that too held the car to a quarter of its yaw
            # rate at 2 m/s, and the deficit detector read the difference as a slide)
            beta_r = self.schedule.torque_only_steady(v, r_r)[0]
        a_meas = self._measured_acceleration(vx, vy, yaw_rate, dt, accel)
        # 1. speed loop, on the signed speed
        e_v = v_r - math.copysign(v, vx)
        force = self._speed_loop(v_r, accel_demand, e_v)
        # 2. stabiliser mode and the friction the road shows
        deficit = self._friction_deficit(v, beta, beta_r, yaw_rate, dt)
        stabilising = self._stabiliser_mode(v, beta, beta_r, deficit, yaw_rate)
        # what the road gave counts while sliding, above deficit_min_speed: below it slip
        # says little (the regularised tyre law, encoder ticks) and the car asks little
        wheel_only = not (stabilising or deficit) and bool(np.any(self.allocator.slip_over_peak))
        a_used = a_meas
        if wheel_only and a_meas is not None:
            # a wheel past its peak carried its share of the friction, and torque vectoring
            # asks it of the tyres without accelerating the body: |a| alone read a dry road
            # as ice (0.03) when a yaw moment's braking wheel slipped
            a_used = max(a_meas, math.hypot(self._tyre_force() / self.params.vehicle.mass,
                                            self._a_y or 0.0))
        self._estimate_friction((stabilising or deficit or wheel_only)
                                and v > self.config.deficit_min_speed, a_meas, a_used, dt)
        if 0.0 <= v < v_r:
            # a car behind its reference speed follows the reference's path (r_r / v_r),
            # not its yaw rate: a motor-limited car started from rest by cmd_vel (v_r at
            # 2 m/s in 0.1 s) turned at 1.4 rad/s where 0.6 was asked, then slid
            beta_r, r_r = beta_r * v / v_r, r_r * v / v_r
        asked = r_r
        beta_r, r_r = self._cap_yaw_rate(v, beta_r, r_r)
        self._held = abs(r_r) < abs(asked)      # the friction estimate holds the target
        # the target's own motion, for the feed-forward (every period: also while the
        # stabiliser has the car, so that its first period back has no stale rate)
        prev, self._ref_prev = self._ref_prev, (beta_r, r_r)
        if prev is not None and dt > 0.0:
            w = min(dt / self.RATE_FILTER_S, 1.0)
            b_dot, r_dot = self._rates
            self._rates = (b_dot + w * ((beta_r - prev[0]) / dt - b_dot),
                           r_dot + w * ((r_r - prev[1]) / dt - r_dot))
        rates = self._rates
        # 3. lateral law: LQR with feed-forward, or the stabiliser
        e_beta, e_r = beta - beta_r, yaw_rate - r_r
        lat_scale = min(max((v - self.LATERAL_BLEND_START) / (self.MIN_LATERAL_SPEED
                                                              - self.LATERAL_BLEND_START),
                            0.0), 1.0)
        withheld = False
        if stabilising:
            delta_cmd, m_z = self._stabiliser(v, beta, yaw_rate)
            withheld = v_r >= v and force > 0.0
            force = min(force, 0.0) if v_r >= v else force   # no drive while sliding
        else:
            delta_cmd, m_z = self._tracking_law(v, beta_r, r_r, e_beta, e_r, lat_scale, rates)
        # 4. steering limits, 5. allocation with traction control, 6. anti-windup
        delta_cmd, steer_sat = self._limit_steering(delta_cmd, v, beta, yaw_rate, dt)
        alloc = self.allocator.allocate(force, m_z, v, yaw_rate, vx, vy, omega, delta_cmd, dt)
        self._torques[:] = alloc.torques_nm
        self._integrate(e_v, force, e_beta, e_r, lat_scale, stabilising,
                        steer_sat or alloc.moment_saturated,
                        alloc.force_saturated or withheld, dt)
        # 7. the actuators' lag: commands ahead of what the wheels should have
        return ControlOutput(self.leads.servo(delta_cmd, dt),
                             self.leads.motors(alloc.torques_nm, dt),
                             np.array([v_r - v, beta_r - beta, r_r - yaw_rate]))

    # -- the steps of the law ------------------------------------------------
    def _speed_loop(self, v_r: float, accel_demand: float, e_v: float) -> float:
        """Return the total longitudinal force: feed-forward plus PI on the speed error."""
        c = self.config
        if v_r <= 0.0:
            # held at standstill: braking wound the integral negative, and what is left of it
            # would drive the stopped car backwards; the proportional term holds it
            self.speed_integral = max(self.speed_integral, 0.0)
        a_ff = accel_demand if (v_r > 0.0 or accel_demand > 0.0) else 0.0
        rolling = math.copysign(self.rolling_force, v_r) * (v_r > c.rolling_feed_forward_speed)
        return self.mass_eff * a_ff + rolling + c.speed_kp * e_v + self.speed_integral

    def _friction_deficit(self, v: float, beta: float, beta_r: float, yaw_rate: float,
                          dt: float) -> bool:
        """
        Tell whether the body turns faster than the path it can curve (r > a_y / v).

        With beta off its reference that is a friction deficit: a car that grips does it
        only briefly; a road that can no longer carry the corner does it at once, well
        before beta reaches max_side_slip.
        """
        c = self.config
        if self._a_y is None or v <= c.deficit_min_speed:
            return False
        sign = math.copysign(1.0, yaw_rate)
        # r - a_y / v is -dbeta/dt: the car's, less what the reference itself does of it
        # (a lane change's reversal: the reference over-rotates too, and the observer's
        # beta lags there); never more than the car's own
        beta_rate_r = 0.0 if self._beta_r_prev is None or dt <= 0.0 else \
            (beta_r - self._beta_r_prev) / dt
        self._beta_r_prev = beta_r
        over = (yaw_rate - self._a_y / v) * sign - max(-beta_rate_r * sign, 0.0)
        self._over_rotation += min(dt / c.deficit_filter_s, 1.0) * (over - self._over_rotation)
        return (self._over_rotation > c.deficit_rate_ratio * abs(yaw_rate) + c.deficit_rate_offset
                and abs(beta - beta_r) > c.deficit_side_slip)

    def gripping_side_slip(self, v: float, yaw_rate: float) -> float:
        """
        Return the side slip (rad) of the car gripping on a steady circle at v and yaw_rate.

        The rear axle carries m a_y l_f / L at slip angle -beta + r l_r / v (linear tyres,
        the plant's C_r): beta = r l_r / v - m v r l_f / (C_r L). At low speed the kinematic
        l_r r / v, which is large: a car that crawls round a tight corner is not sliding.
        """
        q = self.plant
        lf, lr = q.cog_to_front_axle, q.cog_to_rear_axle
        v = max(v, self.MIN_LATERAL_SPEED)
        return yaw_rate * (lr / v - q.mass * v * lf / (q.rear_axle_cornering_stiffness
                                                       * (lf + lr)))

    def _stabiliser_mode(self, v: float, beta: float, beta_r: float, deficit: bool,
                         yaw_rate: float) -> bool:
        """
        Enter or leave the stabiliser; return whether it is on.

        |beta| beyond max_side_slip counts only where beta is also off its reference (at
        low speed and large steering the kinematic side slip alone exceeds it); a deficit
        starts it at once when the controller steers (torque-only waits for max_side_slip).
        Leaving: beta small, or back on its reference (with hysteresis), and no deficit.
        """
        c = self.config
        lateral_ok = v > self.MIN_LATERAL_SPEED
        early = deficit and self.steering_mode != 'torque_only'
        e_beta_abs = abs(beta - beta_r)
        # off its reference, and off what a gripping car has at its own speed and yaw rate
        # (starting up, the reference runs ahead: its beta_r is that of a faster car)
        sliding = e_beta_abs > c.deficit_side_slip and abs(
            beta - self.gripping_side_slip(v, yaw_rate)) > c.deficit_side_slip
        if lateral_ok and ((abs(beta) > c.max_side_slip and sliding) or early):
            if not self.stabilising:
                self.lat_integral[:] = 0.0
            self.stabilising = True
        elif self.stabilising and (not lateral_ok or (not early and (
                abs(beta) < c.stabiliser_exit_ratio * c.max_side_slip
                or e_beta_abs < c.stabiliser_exit_ratio * c.deficit_side_slip))):
            self.stabilising = False
            self.lat_integral[:] = 0.0
        return self.stabilising

    def _tyre_force(self) -> float:
        """Return sum |F| (N) the last period's torques asked of the tyres, longitudinally."""
        radius = self.allocator.radius
        return sum(abs(float(self._torques[k])) / float(radius[k]) for k in range(4))

    def _estimate_friction(self, sliding: bool, a_meas: float | None, a_used: float | None,
                           dt: float) -> None:
        """
        While sliding, what the road gave is what it has; afterwards relax back up.

        ``a_meas`` is the body's |a| (m/s^2), ``a_used`` what the tyres carried (>= it).
        """
        c = self.config
        mu_peak = self.params.tyre.peak_mu
        if a_meas is not None:
            if self._a_probe is None:
                self._a_probe = a_meas
            self._a_probe += min(dt / self.PROBE_FILTER_S, 1.0) * (a_meas - self._a_probe)
        if sliding and a_used is not None:
            self.mu_estimate = min(self.mu_estimate,
                                   max(a_used / self.params.vehicle.gravity,
                                       c.min_friction_estimate * mu_peak))
        elif self._held:
            # asked more than the estimate allows: probe upward slowly (a road that
            # improved), and only while the car delivers what the estimate lets it have
            # (else the road gives no more; an estimate above it would cycle into the limit)
            given = c.yaw_rate_friction_margin * self.mu_estimate * self.params.vehicle.gravity
            if self._a_probe is not None and self._a_probe >= self.PROBE_DELIVERED * given:
                self.mu_estimate = min(self.mu_estimate * (1.0 + c.friction_probe * dt),
                                       mu_peak)
        else:
            self.mu_estimate = min(self.mu_estimate + c.friction_recovery * dt, mu_peak)

    def _cap_yaw_rate(self, v: float, beta_r: float, r_r: float) -> tuple[float, float]:
        """Hold the yaw-rate target to what the estimated friction carries (a steady pair)."""
        c = self.config
        r_cap = (c.yaw_rate_friction_margin * self.mu_estimate * self.params.vehicle.gravity
                 / max(v, self.MIN_LATERAL_SPEED))
        if abs(r_r) > r_cap:
            beta_r *= r_cap / abs(r_r)
            r_r = math.copysign(r_cap, r_r)
        return beta_r, r_r

    def _stabiliser(self, v: float, beta: float, yaw_rate: float) -> tuple[float, float]:
        """Front wheels along their velocity; a yaw moment damps r toward the path's r."""
        c, p = self.config, self.params
        front_align = beta + yaw_rate * p.vehicle.cog_to_front_axle / max(
            v, self.MIN_LATERAL_SPEED)
        delta_cmd = 0.0 if self.steering_mode == 'torque_only' else front_align
        # the path's curvature r = a_y / v, with a_y bounded by the friction seen
        a_y = 0.0 if self._a_y is None else self._a_y
        a_lim = self.mu_estimate * p.vehicle.gravity
        r_path = min(max(a_y, -a_lim), a_lim) / max(v, self.MIN_LATERAL_SPEED)
        m_z = -p.vehicle.yaw_inertia * c.stability_yaw_damping * (yaw_rate - r_path)
        return delta_cmd, m_z

    def _tracking_law(self, v: float, beta_r: float, r_r: float, e_beta: float, e_r: float,
                      lat_scale: float, rates: tuple[float, float]) -> tuple[float, float]:
        """Feed-forward (the reference's state and ``rates``) plus the LQR on the errors."""
        k = self.gain(v)
        if self.steering_mode == 'torque_only':
            m_ff = self._torque_only_map.moment(v, r_r) if self._torque_only_map is not None \
                else self.schedule.torque_only_steady(v, r_r)[1]
            z = np.array([e_beta, e_r, self.lat_integral[0]])
            return 0.0, m_ff + lat_scale * float(-(k @ z)[0])
        delta_ff, m_ff = self.schedule.feed_forward(v, beta_r, r_r, rates, self.params.tyre)
        z = np.array([e_beta, e_r, self.lat_integral[0], self.lat_integral[1]])
        u_fb = -(k @ z)
        return delta_ff + lat_scale * float(u_fb[0]), m_ff + lat_scale * float(u_fb[1])

    def _limit_steering(self, delta_cmd: float, v: float, beta: float, yaw_rate: float,
                        dt: float) -> tuple[float, bool]:
        """Front slip angle below the friction peak, then the angle and rate limits."""
        c, p = self.config, self.params
        steer_sat = False
        if v > self.MIN_LATERAL_SPEED and self.steering_mode != 'torque_only':
            front_align = beta + yaw_rate * p.vehicle.cog_to_front_axle / v
            alpha_max = c.slip_margin * p.tyre.peak_slip
            lo, hi = front_align - alpha_max, front_align + alpha_max
            steer_sat = not lo <= delta_cmd <= hi
            delta_cmd = min(max(delta_cmd, lo), hi)
        lim = p.vehicle.max_steering_angle
        steer_sat = steer_sat or abs(delta_cmd) > lim
        delta_cmd = min(max(delta_cmd, -lim), lim)
        step = c.max_steering_rate * dt
        delta_cmd = min(max(delta_cmd, self.last_steering - step), self.last_steering + step)
        self.last_steering = delta_cmd
        return delta_cmd, steer_sat

    def _integrate(self, e_v: float, force: float, e_beta: float, e_r: float,
                   lat_scale: float, stabilising: bool, lateral_saturated: bool,
                   force_saturated: bool, dt: float) -> None:
        """Anti-windup by conditional integration: not while pushing into a limit."""
        c = self.config
        if not (force_saturated and math.copysign(1.0, e_v) == math.copysign(1.0, force)):
            self.speed_integral = min(max(self.speed_integral + c.speed_ki * e_v * dt,
                                          -c.speed_integral_limit), c.speed_integral_limit)
        if lat_scale > 0.0 and not stabilising and not lateral_saturated:
            if self.steering_mode == 'torque_only':
                self.lat_integral[0] += e_r * dt
            else:
                self.lat_integral[0] += e_beta * dt
                self.lat_integral[1] += e_r * dt

    def _measured_acceleration(self, vx: float, vy: float, r: float, dt: float,
                               accel: tuple[float, float] | None) -> float | None:
        """Return |a| of the CoG: measured, or from consecutive velocities (None at first)."""
        prev, self._prev_v = self._prev_v, (vx, vy)
        if accel is not None:
            ax, ay = (float(a) for a in accel)
            if not (math.isfinite(ax) and math.isfinite(ay)):
                raise InputError(f'accel: must be finite, got {accel!r}')
            self._a_y = ay
            return math.hypot(ax, ay)
        if prev is None or dt <= 0.0:
            return None
        ax = (vx - prev[0]) / dt - r * vy
        ay = (vy - prev[1]) / dt + r * vx
        self._a_y = ay
        return math.hypot(ax, ay)
