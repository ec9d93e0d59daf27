"""Helpers of the soak, fault and load scripts: processes, probes, /proc figures."""
from __future__ import annotations

import os
from pathlib import Path

from fourwd_sim import config_path
from fourwd_sim.processes import NodeProcess, Probe  # noqa: F401 - re-exported

PARAMS = str(config_path('model_car.yaml'))


def rss_mb(pid: int) -> float:
    """Resident set size of a process, MiB."""
    for line in Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1]) / 1024.0
    return float('nan')


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process, s."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def start_car(logdir: Path, domain: int, ns: str = '', extra: dict[str, list[str]] | None = None,
              names: tuple[str, ...] = ('simulator', 'reference_model', 'controller')
              ) -> list[NodeProcess]:
    """Start the nodes of one car (optionally in a namespace) on a domain."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    out = []
    for n in names:
        args = ['--params-file', PARAMS] + (['-r', f'__ns:={ns}'] if ns else [])
        args += (extra or {}).get(n, [])
        tag = (ns.strip('/') + '_' if ns else '') + n
        out.append(NodeProcess(n, args, logdir / f'{tag}.log', env))
    return out
