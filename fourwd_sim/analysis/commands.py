"""Analysis subcommands of ``fourwd-sim``: analyze (identify and limits follow)."""
from __future__ import annotations

import argparse
from pathlib import Path


def _cmd_analyze(args: argparse.Namespace) -> int:
    from .report import write_report

    path = write_report(args.bag, args.out)
    print(path)
    return 0


def add_subcommands(sub: "argparse._SubParsersAction[argparse.ArgumentParser]",
                    default_params: str) -> None:
    """Register analysis subcommands on the CLI parser."""
    s = sub.add_parser("analyze", help="plots and report.md from a bag")
    s.add_argument("bag", type=Path, help="rosbag2 directory (or its .mcap file)")
    s.add_argument("--out", type=Path, required=True, help="output directory")
    s.set_defaults(func=_cmd_analyze)
