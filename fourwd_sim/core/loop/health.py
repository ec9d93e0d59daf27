"""
The simulator's health, once a period, without ROS: what its diagnostics say.

The level follows the worst condition: integrator steps that did not converge (the state
is then not a solution of the model) are an error; a car on zero torque after its command
timeout is a warning. The achieved real-time factor is measured over the last period.
"""
from __future__ import annotations

from dataclasses import dataclass

OK, WARN, ERROR = 0, 1, 2


@dataclass(frozen=True)
class Health:
    """One report: level (OK/WARN/ERROR), message, key-values, and a new error to log."""

    level: int
    message: str
    values: dict[str, str]
    log_error: str | None


class HealthMonitor:
    """Builds the simulator's reports; reports each newly failed step once in ``log_error``."""

    def __init__(self, now_s: float, sim_time_s: float = 0.0) -> None:
        self._window = (now_s, sim_time_s)
        self.achieved_real_time_factor = 0.0
        self._failures_reported = 0

    def forget_failures(self) -> None:
        """Log failures again from here on (the car was reset)."""
        self._failures_reported = 0

    def report(self, now_s: float, sim_time_s: float, steps: int, failures: int,
               timed_out: list[str], surface: str, rejected_total: int,
               counters: dict[str, int], lifted: list[str] | None = None) -> Health:
        """
        Report at wall time ``now_s`` (monotonic, s) and sim time ``sim_time_s`` (s).

        ``timed_out`` names the cars on zero torque; ``counters`` (received and rejected
        messages per topic) follow the totals in the values; ``lifted`` names the wheels
        that were off the ground since the last report (e.g. ``car1 FL``).
        """
        w0, t0 = self._window
        if now_s > w0:
            self.achieved_real_time_factor = (sim_time_s - t0) / (now_s - w0)
        self._window = (now_s, sim_time_s)
        log_error = None
        if failures:
            level, message = ERROR, f'{failures} integrator steps did not converge'
            if failures > self._failures_reported:
                log_error = (f'{failures - self._failures_reported} integrator steps did not '
                             f'converge (total {failures}): the state is not a solution of '
                             'the model')
                self._failures_reported = failures
        elif timed_out:
            level, message = WARN, f"command timeout, zero torque: {', '.join(timed_out)}"
        elif lifted:
            level, message = WARN, f"wheel(s) off the ground: {', '.join(lifted)}"
        else:
            level, message = OK, 'ok'
        values = {'sim_time_s': f'{sim_time_s:.3f}', 'steps': str(steps),
                  'real_time_factor_achieved': f'{self.achieved_real_time_factor:.3f}',
                  'newton_failures': str(failures), 'rejected_total': str(rejected_total),
                  'surface': surface, 'lifted': ' '.join(lifted or []) or 'none'}
        values.update({k: str(n) for k, n in counters.items()})
        return Health(level, message, values, log_error)
