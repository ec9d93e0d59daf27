"""``fourwd-sim bag info``: what ``ros2 bag info`` prints, from the bag's metadata."""
from __future__ import annotations

from datetime import datetime, timezone
from pathlib import Path

from .reader import BagError

_RELIABILITY = {0: 'system_default', 1: 'reliable', 2: 'best_effort', 3: 'unknown',
                4: 'best_available'}
_DURABILITY = {0: 'system_default', 1: 'transient_local', 2: 'volatile', 3: 'unknown',
               4: 'best_available'}
_HISTORY = {0: 'system_default', 1: 'keep_last', 2: 'keep_all', 3: 'unknown'}


def _size(n: int) -> str:
    for unit in ('B', 'KiB', 'MiB', 'GiB'):
        if n < 1024 or unit == 'GiB':
            return f'{n:.1f} {unit}' if unit != 'B' else f'{n} B'
        n /= 1024
    return f'{n} B'   # pragma: no cover


def _time(ns: int) -> str:
    t = datetime.fromtimestamp(ns / 1e9, tz=timezone.utc)
    return f'{t.strftime("%b %d %Y %H:%M:%S")}.{ns % 1_000_000_000:09d} ({ns / 1e9:.9f})'


def _qos(q) -> str:
    def code(v) -> int:
        return int(getattr(v, 'value', v))
    text = (f'{_RELIABILITY.get(code(q.reliability), q.reliability)}, '
            f'{_DURABILITY.get(code(q.durability), q.durability)}')
    if code(q.history) in (1, 2):       # a publisher's history is unknown to the graph
        text += f', {_HISTORY[code(q.history)]} {q.depth}'
    return text


def bag_info(path: Path) -> str:
    """Return the summary of a bag directory (raise :class:`BagError` if it is not one)."""
    from rosbags.rosbag2 import Reader
    from rosbags.rosbag2.errors import ReaderError

    path = Path(path)
    if not (path / 'metadata.yaml').is_file():
        raise BagError(f'{path}: no metadata.yaml (not a bag directory, or a bag cut short: '
                       '`fourwd-sim bag repair` completes it)')
    try:
        reader = Reader(path)
        reader.open()
    except ReaderError as exc:
        raise BagError(f'{path}: cannot read the bag ({exc})') from None
    try:
        files = sorted(p for p in path.iterdir() if p.suffix in ('.mcap', '.db3'))
        size = sum(p.stat().st_size for p in files)
        storage = 'mcap' if any(p.suffix == '.mcap' for p in files) else 'sqlite3'
        lines = [f'Files:             {", ".join(p.name for p in files)}',
                 f'Bag size:          {_size(size)}',
                 f'Storage id:        {storage}',
                 f'ROS Distro:        {reader.ros_distro or "unknown"}',
                 f'Duration:          {reader.duration / 1e9:.9f}s']
        if reader.message_count:
            lines += [f'Start:             {_time(reader.start_time)}',
                      f'End:               {_time(reader.end_time - 1)}']
        lines.append(f'Messages:          {reader.message_count}')
        conns = sorted(reader.connections, key=lambda c: c.topic)
        for k, c in enumerate(conns):
            head = 'Topic information: ' if k == 0 else ' ' * 19
            qos = getattr(c.ext, 'offered_qos_profiles', []) or []
            qos_text = '; '.join(_qos(q) for q in qos) or 'unknown'
            lines.append(f'{head}Topic: {c.topic} | Type: {c.msgtype} | Count: {c.msgcount} '
                         f'| Serialization Format: {c.ext.serialization_format} | QoS: {qos_text}')
        return '\n'.join(lines)
    finally:
        reader.close()
