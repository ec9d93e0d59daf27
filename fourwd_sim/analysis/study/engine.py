"""
Run a study on a ``dask.distributed`` cluster, streaming each task's rows to the output.

Without a scheduler address: a :class:`distributed.LocalCluster` of worker processes on
127.0.0.1, one thread each and ``NUMBA_NUM_THREADS=1`` (no oversubscription). The tasks are
the spec's (:data:`.spec.CARS_PER_TASK` cars each), whatever the number of workers; each
finished task is written to ``DIR/parts/`` at once (whole or not at all), so a run killed
and started again runs only the tasks without a part, and the assembled results equal an
uninterrupted run's.
"""
from __future__ import annotations

import json
import math
import os
from pathlib import Path
import shutil
import sys
import time
from typing import Any, TextIO
import uuid

from .spec import Study, StudyError

#: How long (s) a worker outlives its scheduler or nanny before it exits.
WORKER_DEATH_TIMEOUT_S = 10.0
#: How long (s) ``--scheduler ADDRESS`` waits for the scheduler to answer, by default.
CONNECT_TIMEOUT_S = 5.0
TEXT_COLUMNS = ('surface', 'steering_limited_by', 'torque_only_limited_by')


def have_engine() -> bool:
    """Tell whether the study extra (dask.distributed, SALib, pyarrow) is installed."""
    import importlib.util

    return all(importlib.util.find_spec(m) is not None
               for m in ('distributed', 'SALib', 'pyarrow'))


class Progress:
    """Cars done, rate and time left: a bar on a terminal, one line per 10 % in a log."""

    def __init__(self, total: int, done: int, stream: TextIO = sys.stderr) -> None:
        self.total, self.done, self.stream = total, done, stream
        self.t0, self.start_done = time.monotonic(), done
        self._tty = hasattr(stream, 'isatty') and stream.isatty()
        self._decile = (10 * done) // max(total, 1)
        self.show(force=True)

    def step(self, n: int) -> None:
        self.done += n
        self.show()

    def show(self, force: bool = False) -> None:
        elapsed = time.monotonic() - self.t0
        rate = (self.done - self.start_done) / elapsed if elapsed > 0 else 0.0
        left = (self.total - self.done) / rate if rate > 0 else math.inf
        pct = 100 * self.done // max(self.total, 1)
        text = (f'study: {self.done}/{self.total} cars ({pct}%), {rate:.2f} cars/s, '
                + (f'{left:.0f} s left' if math.isfinite(left) else 'time left unknown'))
        decile = (10 * self.done) // max(self.total, 1)
        if self._tty:
            bar = '#' * (30 * self.done // max(self.total, 1))
            end = '\n' if self.done >= self.total else ''
            self.stream.write(f'\r[{bar:30s}] {text}{end}')
            self.stream.flush()
        elif force or decile > self._decile or self.done >= self.total:
            self._decile = decile
            self.stream.write(text + '\n')
            self.stream.flush()


def _table(rows: list[dict], study: Study):
    import pyarrow as pa

    names = list(rows[0]) if rows else ['car', *study.keys, 'speed', 'surface']
    cols = {}
    for name in names:
        vals = [r.get(name) for r in rows]
        if name == 'car' or name == 'max_steering_uncertain':
            cols[name] = pa.array(vals, pa.int64())
        elif name in TEXT_COLUMNS:
            cols[name] = pa.array(vals, pa.string())
        elif name.endswith('.passed'):   # a procedure's verdict
            cols[name] = pa.array(vals, pa.bool_())
        else:
            cols[name] = pa.array([None if v is None or (isinstance(v, float) and math.isnan(v))
                                   else float(v) for v in vals], pa.float64())
    return pa.table(cols)


def _write_atomic(path: Path, write) -> None:
    tmp = path.with_name(f'.{path.name}.{os.getpid()}.tmp')
    write(tmp)
    os.replace(tmp, path)


def _part(out: Path, task: int) -> Path:
    return out / 'parts' / f'task-{task:06d}.parquet'


def prepare(study: Study, out: Path, force: bool) -> list[int]:
    """Claim the directory for this spec; return the tasks still to run."""
    out.mkdir(parents=True, exist_ok=True)
    stamp = out / 'study.json'
    mine = {'spec': str(study.path), 'digest': study.digest, 'cars': study.n_cars,
            'tasks': study.n_tasks}
    if stamp.is_file():
        try:
            theirs = json.loads(stamp.read_text())
        except ValueError:
            theirs = {}
        if theirs.get('digest') != study.digest:
            if not force:
                raise StudyError(f'{out}: holds the results of another spec '
                                 f"({theirs.get('spec', '?')}); use --force to start over")
            shutil.rmtree(out / 'parts', ignore_errors=True)
    (out / 'parts').mkdir(exist_ok=True)
    _write_atomic(stamp, lambda p: p.write_text(json.dumps(mine, indent=2) + '\n'))
    return [t for t in range(study.n_tasks) if not _part(out, t).is_file()]


def _reachable(scheduler: str, timeout_s: float) -> None:
    """Refuse at once a tcp:// address where nothing listens (distributed retries for long)."""
    import socket
    from urllib.parse import urlsplit

    parts = urlsplit(scheduler if '://' in scheduler else f'tcp://{scheduler}')
    try:
        host, port = parts.hostname, parts.port
    except ValueError:
        raise StudyError(f'--scheduler {scheduler}: not an address (tcp://HOST:PORT)') from None
    if parts.scheme != 'tcp' or not host or port is None:
        return      # another transport (tls://, inproc://): distributed checks it
    try:
        socket.create_connection((host, port), timeout=timeout_s).close()
    except OSError as exc:
        why = exc.strerror or type(exc).__name__
        raise StudyError(f'--scheduler {scheduler}: {why.lower()} (no dask scheduler '
                         'listens there)') from None


def connect(scheduler: str, timeout_s: float = CONNECT_TIMEOUT_S) -> Any:
    """
    Return a :class:`distributed.Client` of the scheduler at ``scheduler``.

    Raises :class:`.StudyError` naming the address when nothing answers within
    ``timeout_s``: one line, before the output directory is touched. distributed's own
    retries log a traceback per attempt (kept off the terminal here), and a peer that
    accepts but never speaks dask made ``Client`` wait for good: it is made in a thread
    given ``timeout_s`` and left behind if it does not return.
    """
    import logging
    import threading

    from distributed import Client

    if not timeout_s > 0:
        raise StudyError(f'--connect-timeout: must be > 0 s, got {timeout_s}')
    _reachable(scheduler, timeout_s)
    quiet = [logging.getLogger(n) for n in ('distributed', 'tornado')]
    levels = [lg.level for lg in quiet]
    for lg in quiet:
        lg.setLevel(logging.CRITICAL + 1)
    box: dict[str, Any] = {}

    def make() -> None:
        try:
            box['client'] = Client(scheduler, timeout=timeout_s)
        except Exception as exc:  # noqa: BLE001 - reported below, as one line
            box['error'] = exc

    worker = threading.Thread(target=make, name='fourwd-study-connect', daemon=True)
    worker.start()
    worker.join(timeout_s + 1.0)
    if worker.is_alive():       # still waiting: its late log lines stay off the terminal
        raise StudyError(f'--scheduler {scheduler}: no dask scheduler answered within '
                         f'{timeout_s:g} s (something accepts connections there)')
    for lg, level in zip(quiet, levels):
        lg.setLevel(level)
    if 'client' in box:
        return box['client']
    why = ' '.join(str(box['error']).split()) or type(box['error']).__name__
    raise StudyError(f'--scheduler {scheduler}: no dask scheduler answered within '
                     f'{timeout_s:g} s ({why[:160]})')


def _client(workers: int, scheduler: str | None):
    from distributed import Client, LocalCluster

    if scheduler:
        return connect(scheduler), None
    os.environ['NUMBA_NUM_THREADS'] = '1'        # inherited by the worker processes
    # dashboard_address=None still serves the scheduler's HTTP routes, on 0.0.0.0:8787:
    # every interface, and a second cluster on the machine warned of the port in use
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           host='127.0.0.1', dashboard_address='127.0.0.1:0',
                           death_timeout=WORKER_DEATH_TIMEOUT_S, silence_logs=40)
    return Client(cluster), cluster


def run_tasks(study: Study, out: Path, todo: list[int], workers: int,
              scheduler: str | None, stream: TextIO = sys.stderr, client: Any = None) -> None:
    """
    Run the given tasks on the cluster; write each task's part as it finishes.

    ``client``: a connected :class:`distributed.Client` to use (and leave open), else one
    of ``workers`` local processes or of the ``scheduler`` address is made and closed.
    """
    import pyarrow.parquet as pq
    from distributed import as_completed

    from .measures import run_task

    cars = {t: len(study.task_cars(t)) for t in range(study.n_tasks)}
    progress = Progress(study.n_cars, study.n_cars - sum(cars[t] for t in todo), stream)
    if not todo:
        return
    given = client is not None
    cluster = None
    if not given:
        client, cluster = _client(workers, scheduler)
    try:
        # keys of this run only: a client shared between runs (a benchmark) must not hand
        # one run the other's futures
        run = uuid.uuid4().hex[:8]
        shared = client.scatter(study, broadcast=True, hash=False)
        futures = {client.submit(run_task, shared, t,
                                 key=f'fourwd-study-{study.digest}-{run}-{t}', retries=3): t
                   for t in todo}
        for fut in as_completed(futures):
            t = futures[fut]
            table = _table(fut.result(), study)
            _write_atomic(_part(out, t), lambda p: pq.write_table(table, p))
            progress.step(cars[t])
    finally:
        if not given:
            client.close()
        if cluster is not None:
            cluster.close()


def assemble(study: Study, out: Path) -> Any:
    """Join the parts, sorted by car, surface, speed: results.parquet and results.csv."""
    import pyarrow as pa
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    tables = [pq.read_table(_part(out, t)) for t in range(study.n_tasks)]
    table = pa.concat_tables(tables)
    order = sorted(range(table.num_rows), key=lambda i: (
        table['car'][i].as_py(), study.surfaces.index(table['surface'][i].as_py()),
        table['speed'][i].as_py()))
    table = table.take(pa.array(order, pa.int64()))
    _write_atomic(out / 'results.parquet', lambda p: pq.write_table(table, p))
    _write_atomic(out / 'results.csv', lambda p: pacsv.write_csv(table, p))
    return table
