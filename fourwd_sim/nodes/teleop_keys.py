"""Keyboard driving: which key changes the command how (no ROS, no terminal handling)."""
from __future__ import annotations

from dataclasses import dataclass, replace

#: key -> action; arrow keys arrive as ANSI escape sequences
KEYS = {
    'w': 'faster', '\x1b[A': 'faster', 's': 'slower', '\x1b[B': 'slower',
    'a': 'left', '\x1b[D': 'left', 'd': 'right', '\x1b[C': 'right',
    ' ': 'stop', 'q': 'quit', '\x03': 'quit',
}
HELP = ('w/up faster  s/down slower  a/left steer left  d/right steer right  '
        'space stop  q quit')


@dataclass(frozen=True)
class TeleopCommand:
    """What teleop asks for: speed (m/s, >= 0) and front-wheel angle (rad, + = left)."""

    speed_m_s: float = 0.0
    steering_rad: float = 0.0


@dataclass(frozen=True)
class TeleopLimits:
    """Step per key press and bounds (m/s, rad)."""

    speed_step: float = 0.25
    steering_step: float = 0.05
    max_speed: float = 5.0
    max_steering: float = 0.4


def apply_key(cmd: TeleopCommand, key: str, limits: TeleopLimits) -> TeleopCommand | None:
    """Return the command after a key (None: quit); unknown keys change nothing."""
    action = KEYS.get(key.lower() if len(key) == 1 else key)
    clamp = lambda v, hi, lo: min(max(v, lo), hi)  # noqa: E731
    if action == 'quit':
        return None
    if action == 'stop':
        return TeleopCommand()
    if action in ('faster', 'slower'):
        dv = limits.speed_step if action == 'faster' else -limits.speed_step
        return replace(cmd, speed_m_s=clamp(round(cmd.speed_m_s + dv, 9), limits.max_speed,
                                            0.0))
    if action in ('left', 'right'):
        ds = limits.steering_step if action == 'left' else -limits.steering_step
        m = limits.max_steering
        return replace(cmd, steering_rad=clamp(round(cmd.steering_rad + ds, 9), m, -m))
    return cmd


def split_keys(data: str) -> list[str]:
    """Split terminal input into keys (an escape sequence is one key)."""
    keys, i = [], 0
    while i < len(data):
        if data.startswith('\x1b[', i) and i + 2 < len(data):
            keys.append(data[i:i + 3])
            i += 3
        else:
            keys.append(data[i])
            i += 1
    return keys
