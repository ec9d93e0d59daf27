"""
The package's structure as its imports draw it: one-way layers, no cycle, an exact cache key.

The import graph is built here from the sources with :mod:`ast`, independently of
:mod:`fourwd_sim.core.model.cache_key`, counting imports inside functions and under
``if TYPE_CHECKING:`` too (a type a module needs is a dependency: params/validation.py
took ModelParams that way from the module that imports it).
"""
from __future__ import annotations

import ast
from pathlib import Path
import shutil
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parent.parent
PKG = ROOT / 'fourwd_sim'
#: The layers, bottom first: a module may import from its own layer and those below.
LAYERS = ('fourwd_sim', 'fourwd_sim.errors', 'fourwd_sim.checks', 'fourwd_sim.topics',
          'fourwd_sim.params',
          'fourwd_sim.core.model', 'fourwd_sim.core.solver', 'fourwd_sim.core.control',
          'fourwd_sim.core.loop', 'fourwd_sim.core.kernels', 'fourwd_sim.core')


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix('').parts)
    return '.'.join(parts[:-1] if parts[-1] == '__init__' else parts)


MODULES = {module_name(p): p for p in PKG.rglob('*.py') if 'interfaces' not in p.parts}


def _imports(name: str, path: Path) -> set[str]:
    package = name if path.name == '__init__.py' else name.rsplit('.', 1)[0]
    out: set[str] = set()

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name in MODULES)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split('.')[:len(package.split('.')) - node.level + 1]
                target = '.'.join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ''
            for a in node.names:
                sub = f'{target}.{a.name}'
                out.add(sub if sub in MODULES else target)
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(ast.parse(path.read_text()))
    return {m for m in out if m in MODULES and m != name}


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's strongly connected components with more than one module (or a self-loop)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def strong(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    sys.setrecursionlimit(10000)
    for v in sorted(graph):
        if v not in index:
            strong(v)
    return out


def test_the_graph_sees_lazy_imports() -> None:
    # the kernels' set-up imports the stepping session inside a function
    assert 'fourwd_sim.core.loop.stepping' in GRAPH['fourwd_sim.core.kernels']
    assert len(GRAPH) > 60 and sum(map(len, GRAPH.values())) > 150


def test_no_import_cycle_among_package_modules() -> None:
    assert _cycles(GRAPH) == []


def test_the_cycle_finder_finds_a_cycle() -> None:
    assert _cycles({'a': {'b'}, 'b': {'c'}, 'c': {'a'}, 'd': {'a'}}) == [['a', 'b', 'c']]


def _layer(name: str) -> int | None:
    best = None
    for i, prefix in enumerate(LAYERS):
        # the package's __init__ (config_path, the version) is a layer of its own
        if name == prefix or (prefix != 'fourwd_sim' and name.startswith(prefix + '.')):
            if best is None or len(prefix) > len(LAYERS[best]):
                best = i
    return best


def test_params_and_core_import_only_downwards() -> None:
    """Params -> model -> solver -> control -> loop; nothing there imports nodes, bags, ROS."""
    wrong = []
    for name, deps in GRAPH.items():
        mine = _layer(name)
        if mine is None:
            continue
        for dep in deps:
            theirs = _layer(dep)
            if theirs is None or theirs > mine:
                wrong.append(f'{name} -> {dep}')
    assert wrong == []


def test_no_module_name_is_used_twice_with_other_contents() -> None:
    """Tracebacks show base names: core/controller.py beside nodes/controller.py misleads."""
    by_base: dict[str, list[str]] = {}
    for name, path in MODULES.items():
        if path.name != '__init__.py':
            by_base.setdefault(path.name, []).append(name)
    assert {b: n for b, n in by_base.items() if len(n) > 1} == {}


def test_teleop_key_bindings_and_node_settings_live_outside_core() -> None:
    assert not (PKG / 'core' / 'teleop.py').exists()
    core_sources = '\n'.join(p.read_text() for p in (PKG / 'core').rglob('*.py'))
    for name in ('SIMULATOR_SPECS', 'TELEOP_SPECS', 'KEYS = {'):
        assert name not in core_sources


# -- the kernels' cache key -------------------------------------------------------------

def _defines_a_kernel(path: Path) -> bool:
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.FunctionDef):
            for d in node.decorator_list:
                target = d.func if isinstance(d, ast.Call) else d
                if isinstance(target, ast.Name) and target.id == 'njit':
                    return True
    return False


def test_the_cache_key_names_every_module_that_defines_a_kernel() -> None:
    from fourwd_sim.core.model.cache_key import KERNEL_MODULES

    assert sorted(n for n, p in MODULES.items() if _defines_a_kernel(p)) == sorted(
        KERNEL_MODULES)


def test_the_cache_key_covers_what_the_kernels_import_and_nothing_else() -> None:
    from fourwd_sim.core.model.cache_key import closure, KERNEL_MODULES

    want: set[str] = set()
    todo = list(KERNEL_MODULES)
    while todo:
        m = todo.pop()
        if m not in want:
            want.add(m)
            todo.extend(GRAPH[m])
    assert set(closure()) == want
    assert 'fourwd_sim.core.model.kernel_layout' in want       # the P_* constants
    assert 'fourwd_sim.params.rcl_yaml' not in want            # no kernel reads a file


def _copy_tree(tmp_path: Path) -> Path:
    """Copy the package and its config (read through the source tree) to tmp_path/src."""
    tree = tmp_path / 'src'
    shutil.copytree(PKG, tree / 'fourwd_sim', ignore=shutil.ignore_patterns('__pycache__'))
    shutil.copytree(ROOT / 'config', tree / 'config')
    return tree


_DIGEST = ('import sys; sys.path.insert(0, sys.argv[1]); '
           'from fourwd_sim.core.model.cache_key import source_digest; '
           'import fourwd_sim.core.model.cache_key as c; assert c.PACKAGE_DIR.parent == '
           '__import__("pathlib").Path(sys.argv[1]), c.PACKAGE_DIR; print(source_digest())')


def _digest(tree: Path) -> str:
    res = subprocess.run([sys.executable, '-c', _DIGEST, str(tree)], capture_output=True,
                         text=True, timeout=120, check=True)
    return res.stdout.strip()


def test_a_comment_outside_the_kernels_keeps_the_key_a_constant_they_read_changes_it(
        tmp_path) -> None:
    tree = _copy_tree(tmp_path)
    key = _digest(tree)
    assert key == _digest(ROOT)
    for rel in ('params/rcl_yaml.py', 'params/files.py', 'core/loop/stepping.py',
                'nodes/simulator.py'):
        path = tree / 'fourwd_sim' / rel
        path.write_text(path.read_text() + '\n# a comment\n')
    assert _digest(tree) == key
    # the P_* slots live in another file than the kernels that read them
    layout = tree / 'fourwd_sim' / 'core' / 'model' / 'kernel_layout.py'
    text = layout.read_text()
    layout.write_text(text + '\n# a comment\n')
    assert _digest(tree) != key
    layout.write_text(text)
    assert _digest(tree) == key
    vehicle = tree / 'fourwd_sim' / 'core' / 'model' / 'vehicle.py'
    text = vehicle.read_text()
    assert '_ROLL_OMEGA_EPS = 0.5' in text
    vehicle.write_text(text.replace('_ROLL_OMEGA_EPS = 0.5', '_ROLL_OMEGA_EPS = 0.25'))
    assert _digest(tree) != key
    vehicle.write_text(text)
    assert _digest(tree) == key
    # a lazy import into a module outside the closure brings that module in
    vehicle = tree / 'fourwd_sim' / 'core' / 'model' / 'vehicle.py'
    vehicle.write_text(vehicle.read_text() + '\n\ndef _x():\n    from ...params import files\n')
    with_lazy = _digest(tree)
    rcl = tree / 'fourwd_sim' / 'params' / 'rcl_yaml.py'
    rcl.write_text(rcl.read_text() + '\n# another comment\n')
    assert _digest(tree) != with_lazy


_AOT_EQUALS_JIT = """
import numpy as np
from fourwd_sim.core.solver import aot
from fourwd_sim.params.files import default_params
from fourwd_sim.core.loop.scenario import parse_scenario, simulate
assert aot.load() is not None, 'set-up did not build the module'
rng = np.random.default_rng(3)
inputs = [{'t': 0.05 * k, 'steering': float(rng.uniform(-0.3, 0.3)),
           'torques': [float(v) for v in rng.uniform(-0.6, 0.6, 4)]} for k in range(20)]
sc = parse_scenario({'duration': 1.0, 'initial_speed': 2.0, 'inputs': inputs})
car = default_params()
fast, jit = simulate(car, sc), simulate(car, sc, use_aot=False)
print(np.array_equal(fast.x, jit.x), np.array_equal(fast.diag, jit.diag))
"""


@pytest.mark.slow       # the suite's one cold compile: every kernel, about 80 s
def test_set_up_compiles_once_then_nothing_after_a_comment_outside_the_kernels(
        tmp_path) -> None:
    import os

    tree = _copy_tree(tmp_path)
    # NUMBA_CPU_NAME=x86-64, a name without FMA whose JIT takes the host's features: a CI
    # runner's CPU name had default features other than its own, and pycc's build gave
    # 1-ulp differences from the JIT's. The ahead-of-time module must follow the JIT there.
    env = {k: v for k, v in os.environ.items() if k != 'NUMBA_CACHE_DIR'} | {
        'HOME': str(tmp_path / 'home'), 'PYTHONPATH': str(tree), 'NUMBA_CPU_NAME': 'x86-64'}

    def set_up(numba_first: bool = False) -> str:
        # numba imported before the package (a user's script, a notebook) reads the
        # environment before jit.py sets the cache directory: the cache must still be ours
        cmd = ['-c', 'import numba, runpy; runpy.run_module("fourwd_sim.core.kernels", '
               'run_name="__main__")'] if numba_first else ['-m', 'fourwd_sim.core.kernels']
        res = subprocess.run([sys.executable, *cmd], cwd=tmp_path, capture_output=True,
                             text=True, timeout=900, env=env)
        assert res.returncode == 0, res.stdout + res.stderr
        return res.stdout

    first = set_up(numba_first=True)
    assert 'kernels: 0 compiled' not in first and ' compiled, 0 loaded' in first, first
    assert 'compiled ahead of time' in first, first
    cache = tmp_path / 'home' / '.cache' / 'fourwd_sim' / 'numba'
    assert any(cache.rglob('*dynamics*.nbi')), sorted(cache.rglob('*'))[:5]
    # a user's process after the set-up (a JIT compile in the process that ran pycc can
    # reuse pycc's compiled callees, so it is not the place to compare)
    res = subprocess.run([sys.executable, '-c', _AOT_EQUALS_JIT], capture_output=True,
                         text=True, timeout=600, env=env, cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.split() == ['True', 'True']
    rcl = tree / 'fourwd_sim' / 'params' / 'rcl_yaml.py'
    rcl.write_text(rcl.read_text() + '\n# a comment\n')
    assert 'kernels: 0 compiled' in set_up()
