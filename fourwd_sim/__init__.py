"""
fourwd_sim: a real-time simulator of a 1:10 four-wheel-drive model car.

``fourwd_sim.core`` is the physics (numpy/scipy/numba, no ROS);
``fourwd_sim.nodes`` are the rclpy shells around it.
"""
from __future__ import annotations

from pathlib import Path

__version__ = '0.1.0'


def config_path(name: str) -> Path:
    """Path of a shipped config file, installed (share/) or in the source tree."""
    here = Path(__file__).resolve().parent
    candidates = [here.parent / 'config' / name]
    try:  # a colcon/ament install puts config under share/fourwd_sim/config
        from ament_index_python.packages import get_package_share_directory

        candidates.insert(0, Path(get_package_share_directory('fourwd_sim')) / 'config' / name)
    except Exception:  # noqa: BLE001 - no ament index: not a ROS install
        pass
    import sys

    candidates.append(Path(sys.prefix) / 'share' / 'fourwd_sim' / 'config' / name)
    for c in candidates:
        if c.is_file():
            return c
    return candidates[-1]
