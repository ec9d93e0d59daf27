"""Analysis subcommands of ``fourwd-sim`` (added as they land)."""
from __future__ import annotations

import argparse


def add_subcommands(sub: "argparse._SubParsersAction[argparse.ArgumentParser]",
                    default_params: str) -> None:
    """Register analysis subcommands on the CLI parser."""
    return None
