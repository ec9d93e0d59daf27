"""
The compiled kernels' cache key: a digest of exactly the sources they are built from.

numba freezes a kernel's module globals (constants such as the ``P_*`` slots) into the
compiled code and, with ``cache=True``, invalidates a cached kernel only when its *own* file
changes, not when a callee or a constant in another file does. A key that missed one such
file would load silently stale physics. So the key covers the modules that define kernels
(:data:`KERNEL_MODULES`) and every package module they import, at any depth and at any
level of the code (a function's lazy import too; ``if TYPE_CHECKING:`` imports run nothing
and are left out). A module outside that closure (a parameters file reader, a node) can
change without a recompile. Read as text with :mod:`ast`: nothing here imports numba.
"""
from __future__ import annotations

import ast
import hashlib
import json
import os
from pathlib import Path

#: The package root (``fourwd_sim/``) and its name.
PACKAGE_DIR = Path(__file__).resolve().parents[2]
PACKAGE = PACKAGE_DIR.name

#: The modules that define ``@njit`` kernels (a test checks the list against the sources).
KERNEL_MODULES = (
    'fourwd_sim.core.model.tyre',
    'fourwd_sim.core.model.vehicle',
    'fourwd_sim.core.solver.actuators',
    'fourwd_sim.core.solver.integrator',
    'fourwd_sim.core.solver.simulate_kernel',
)


def module_path(module: str) -> Path | None:
    """Return the source file of a package module (or package), None if there is none."""
    parts = module.split('.')
    if parts[0] != PACKAGE:
        return None
    base = PACKAGE_DIR.joinpath(*parts[1:])
    for path in (base.with_suffix('.py'), base / '__init__.py'):
        if path.is_file():
            return path
    return None


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == 'TYPE_CHECKING') or (
        isinstance(test, ast.Attribute) and test.attr == 'TYPE_CHECKING')


def _import_nodes(tree: ast.AST) -> list[ast.Import | ast.ImportFrom]:
    out: list[ast.Import | ast.ImportFrom] = []
    stack: list[ast.AST] = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            stack.extend(node.orelse)
            continue
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            out.append(node)
        stack.extend(ast.iter_child_nodes(node))
    return out


def imports_of(module: str, path: Path) -> set[str]:
    """Return the package modules that ``module`` (in ``path``) imports, lazy ones too."""
    package = module if path.name == '__init__.py' else module.rsplit('.', 1)[0]
    found: set[str] = set()
    for node in _import_nodes(ast.parse(path.read_text(encoding='utf-8'))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        else:
            if node.level:
                base = package.split('.')[:len(package.split('.')) - node.level + 1]
                target = '.'.join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ''
            # `from . import aot` names a module, `from .vehicle import f` a name of one;
            # the packages above a module run when it is imported, but no kernel reads them
            targets = [f'{target}.{a.name}' if module_path(f'{target}.{a.name}') else target
                       for a in node.names]
        found.update(t for t in targets if module_path(t) is not None)
    found.discard(module)
    return found


def closure(modules: tuple[str, ...] = KERNEL_MODULES,
            known: dict[str, list[str]] | None = None) -> dict[str, Path]:
    """
    Return every package module the given modules import, at any depth, with its file.

    ``known`` maps a source's SHA-256 to its imports (a file's imports follow from its
    bytes): entries are read from it and added to it, so that a process start parses
    only what changed.
    """
    seen: dict[str, Path] = {}
    todo = list(modules)
    while todo:
        name = todo.pop()
        path = module_path(name)
        if name in seen or path is None:
            continue
        seen[name] = path
        if known is None:
            todo.extend(imports_of(name, path))
            continue
        sha = f'{name}:{hashlib.sha256(path.read_bytes()).hexdigest()}'
        if sha not in known:
            known[sha] = sorted(imports_of(name, path))
        todo.extend(known[sha])
    return dict(sorted(seen.items()))


def source_digest(modules: tuple[str, ...] = KERNEL_MODULES,
                  graph_cache: Path | None = None) -> str:
    """
    Return the cache key: a digest of the names and bytes of :func:`closure`'s files.

    ``graph_cache`` is a JSON file that keeps each source's imports by its digest (about
    30 ms of parsing at every process start otherwise); unreadable or unwritable, it is
    ignored and every file is parsed.
    """
    known: dict[str, list[str]] = {}
    if graph_cache is not None:
        try:
            known = json.loads(graph_cache.read_text(encoding='utf-8'))
            if not isinstance(known, dict):
                known = {}
        except (OSError, ValueError):
            known = {}
    before = len(known)
    files = closure(modules, known)
    h = hashlib.sha256()
    for name, path in files.items():
        h.update(name.encode())
        h.update(path.read_bytes())
    if graph_cache is not None and len(known) != before:
        try:
            graph_cache.parent.mkdir(parents=True, exist_ok=True)
            tmp = graph_cache.with_suffix(f'.{os.getpid()}.tmp')
            tmp.write_text(json.dumps(known, sort_keys=True), encoding='utf-8')
            os.replace(tmp, graph_cache)     # atomic: parallel starts never see half a file
        except OSError:
            pass
    return h.hexdigest()[:16]
