"""
How long a new node process takes to be heard: process start to its first message.

Starts ``reference_model`` (wall clock) N times, one at a time, with a probe subscribed
to its ``reference``; per start prints when the node was constructed and when the probe
had its first message (both from the process start). The difference is DDS discovery.

    ROS_DOMAIN_ID=97 tools/loopback-only .venv/bin/python benchmarks/discovery.py [N]
"""
from __future__ import annotations

import os
from pathlib import Path
import subprocess
import sys
import time

from fourwd_sim.nodes.common import STATE_QOS
from geometry_msgs.msg import TwistStamped
import rclpy

#: Prints the wall time at which the node was constructed, then spins it.
WRAPPER = """
import sys, time
from fourwd_sim.nodes.common import spin_node
from fourwd_sim.nodes.reference_model import ReferenceModelNode
def made():
    node = ReferenceModelNode()
    print(f'CONSTRUCTED {time.time():.6f}', file=sys.stderr, flush=True)
    return node
spin_node(made, sys.argv)
"""


def main(argv: list[str]) -> int:
    """Start the node ``argv[0]`` (default 10) times; print the times and a summary."""
    if os.environ.get('FOURWD_IN_LOOPBACK_NS') != '1':
        print('run under tools/loopback-only', file=sys.stderr)
        return 2
    n = int(argv[0]) if argv else 10
    rclpy.init()
    probe = rclpy.create_node('discovery_probe')
    got: list[float] = []
    probe.create_subscription(TwistStamped, '/d/reference', lambda m: got.append(time.time()),
                              STATE_QOS)
    heard = []
    for k in range(n):
        got.clear()
        t0 = time.time()
        proc = subprocess.Popen([sys.executable, '-c', WRAPPER, '--ros-args', '-r', '__ns:=/d'],
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                                cwd=Path(__file__).resolve().parent)
        while not got and time.time() - t0 < 20.0:
            rclpy.spin_once(probe, timeout_sec=0.005)
        proc.terminate()
        err = proc.communicate(timeout=20)[1]
        made = next((float(ln.split()[1]) - t0 for ln in err.splitlines()
                     if ln.startswith('CONSTRUCTED')), float('nan'))
        first = got[0] - t0 if got else float('nan')
        heard.append(first)
        print(f'start {k + 1:2d}: node constructed {made:.2f} s, first message {first:.2f} s')
    slow = sum(1 for h in heard if h > 1.0)
    print(f'{slow} of {n} starts heard after more than 1 s (longest {max(heard):.2f} s)')
    probe.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
