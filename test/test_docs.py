"""The README and docs/: every link resolves, every module path they name exists."""
from __future__ import annotations

from pathlib import Path
import re

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / 'README.md', *sorted((ROOT / 'docs').glob('*.md'))]
LINK = re.compile(r'\]\(([^)\s]+)\)')
#: a path in backticks that names one of the package's modules or one of the tree's files
PATH = re.compile(r'`((?:fourwd_sim/|core/|params/|nodes/|analysis/|bag/|test/|benchmarks/'
                  r'|tools/|config/|docs/)[\w./-]*\.(?:py|yaml|md|xml|rviz))(?::\w+)?`')
PACKAGE_DIRS = ('core/', 'params/', 'nodes/', 'analysis/', 'bag/')


def _ids(pages: list[Path]) -> list[str]:
    return [str(p.relative_to(ROOT)) for p in pages]


@pytest.mark.parametrize('page', PAGES, ids=_ids(PAGES))
def test_every_link_resolves(page: Path) -> None:
    broken = []
    for target in LINK.findall(page.read_text()):
        if target.startswith(('http://', 'https://', '#', 'mailto:')):
            continue
        path = (page.parent / target.split('#', 1)[0]).resolve()
        if not path.exists():
            broken.append(target)
    assert not broken, f'{page.name}: links to nothing: {broken}'


@pytest.mark.parametrize('page', PAGES, ids=_ids(PAGES))
def test_every_path_named_exists(page: Path) -> None:
    missing = []
    for name in PATH.findall(page.read_text()):
        base = ROOT / 'fourwd_sim' if name.startswith(PACKAGE_DIRS) else ROOT
        if not (base / name).exists():
            missing.append(name)
    assert not missing, f'{page.name}: names what does not exist: {missing}'


def test_the_readme_is_read_in_ten_minutes() -> None:
    assert len((ROOT / 'README.md').read_text().splitlines()) <= 300
