"""
``teleop``: drive the car from a terminal's keyboard, publishing ``drive``.

``drive`` is ackermann_msgs/AckermannDriveStamped (speed, steering_angle), repeated at
``rate_hz`` so that the reference model's driver timeout sees a live driver; the current
command stays on screen. Keys: :data:`fourwd_sim.nodes.teleop_keys.HELP`. Needs a terminal (stdin
a TTY); exits 2 with one line otherwise.
"""
from __future__ import annotations

import os
import select
import sys
import termios
import tty
from typing import Any

from ackermann_msgs.msg import AckermannDriveStamped
from rclpy.node import Node

from .common import COMMAND_QOS, spin_node, ValidatedParameters
from .teleop_keys import apply_key, HELP, split_keys, TeleopCommand, TeleopLimits
from .. import topics
from ..errors import FourWDError
from ..params.node_settings import NODE_SPECS


class TeleopNode(Node):
    """Reads keys without blocking the executor; publishes the command at a fixed rate."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('teleop', **{'allow_undeclared_parameters': True, **kwargs})
        self._params = ValidatedParameters(self, NODE_SPECS['teleop'], lambda v: None,
                                           self._on_params)
        if not os.isatty(sys.stdin.fileno()):
            raise FourWDError('teleop needs a terminal: run it in one (stdin is not a TTY)')
        self._fd = sys.stdin.fileno()
        self._saved = termios.tcgetattr(self._fd)
        tty.setcbreak(self._fd)          # keys one at a time, no echo; Ctrl-C still works
        self._on_params(self._params.values)
        self._cmd = TeleopCommand()
        self._msg = AckermannDriveStamped()
        self._pub = self.create_publisher(AckermannDriveStamped, topics.DRIVE, COMMAND_QOS)
        self.create_timer(1.0 / self._params.values['rate_hz'], self._tick)
        self._write(f'teleop on {self.resolve_topic_name(topics.DRIVE)}: {HELP}\r\n')
        self._show()

    def _on_params(self, values: dict[str, Any]) -> None:
        self._limits = TeleopLimits(values['speed_step'], values['steering_step'],
                                    values['max_speed'], values['max_steering'])

    @staticmethod
    def _write(text: str) -> None:
        sys.stdout.write(text)
        sys.stdout.flush()

    def _show(self) -> None:
        self._write(f'\rspeed {self._cmd.speed_m_s:5.2f} m/s   steering '
                    f'{self._cmd.steering_rad:+.3f} rad   ')

    def _tick(self) -> None:
        while select.select([self._fd], [], [], 0.0)[0]:
            data = os.read(self._fd, 64).decode(errors='ignore')
            if not data:
                break
            for key in split_keys(data):
                cmd = apply_key(self._cmd, key, self._limits)
                if cmd is None:
                    self._publish(TeleopCommand())     # stop the car on the way out
                    self._write('\r\nteleop: quit, car stopped\r\n')
                    raise SystemExit(0)
                self._cmd = cmd
            self._show()
        self._publish(self._cmd)

    def _publish(self, cmd: TeleopCommand) -> None:
        self._msg.header.stamp = self.get_clock().now().to_msg()
        self._msg.drive.speed = float(cmd.speed_m_s)
        self._msg.drive.steering_angle = float(cmd.steering_rad)
        self._pub.publish(self._msg)

    def destroy_node(self) -> None:
        """Give the terminal back as it was."""
        saved = getattr(self, '_saved', None)
        if saved is not None:
            termios.tcsetattr(self._fd, termios.TCSADRAIN, saved)
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    """Console script ``teleop``."""
    spin_node(TeleopNode, args)


if __name__ == '__main__':
    main()
