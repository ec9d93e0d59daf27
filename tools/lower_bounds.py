#!/usr/bin/env python3
"""
Print the lowest supported release series of each dependency in ``setup.py``.

``make test-oldest`` installs with these as constraints and runs ``make test-fast``: the
lower bounds that ``setup.py`` promises are tried, not assumed. A bound ``>=1.24`` becomes
``==1.24.*``, the newest patch release of that series (``mcap>=1.2`` names a series
whose first release is 1.2.1). Reads the requirements from ``setup.py`` itself (no
install needed); a requirement without a lower bound is left free.
"""
from __future__ import annotations

import ast
from pathlib import Path
import re
import sys

ROOT = Path(__file__).resolve().parent.parent


def requirements(setup_py: Path = ROOT / 'setup.py') -> list[str]:
    """Return the install_requires and every extra's requirement strings of setup.py."""
    tree = ast.parse(setup_py.read_text())
    out: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.keyword) and node.arg in ('install_requires', 'extras_require'):
            for const in ast.walk(node.value):
                if isinstance(const, ast.Constant) and isinstance(const.value, str) \
                        and re.match(r'^[A-Za-z0-9_.\-\[\]]+\s*[<>=!~]', const.value):
                    out.append(const.value)
    return out


def lowest(requirement: str) -> str | None:
    """Return ``name==lower.*`` for a requirement with a ``>=`` bound, else None."""
    m = re.match(r'^([A-Za-z0-9_.\-]+)(\[[^\]]*\])?\s*(.*)$', requirement)
    if m is None:
        return None
    bound = re.search(r'>=\s*([0-9][0-9A-Za-z.]*)', m.group(3))
    return f'{m.group(1)}=={bound.group(1)}.*' if bound else None


def main() -> int:
    seen: dict[str, str] = {}
    for req in requirements():
        pin = lowest(req)
        if pin is not None:
            seen.setdefault(pin.split('==')[0].lower(), pin)
    print('\n'.join(seen[k] for k in sorted(seen)))
    return 0


if __name__ == '__main__':
    sys.exit(main())
