"""Make a bag cut short by SIGKILL complete again (summary, index, metadata.yaml)."""
from __future__ import annotations

from pathlib import Path
import sqlite3
from typing import Iterator

from .reader import BagError, scan_mcap
from .writer import BagWriter


def offered_qos(text: str) -> list:
    """
    Return rosbag2's ``offered_qos_profiles`` text as rosbags ``Qos`` profiles ([]: none).

    rosbags parses it (``rosbags.rosbag2.metadata.parse_qos``, inside the range setup.py
    pins); if that is missing or refuses the text, [] (the profiles are then lost: said
    by the caller).
    """
    if not text:
        return []
    try:
        from rosbags.rosbag2.metadata import parse_qos
    except ImportError:             # moved in another rosbags: the fence's fallback
        return []
    try:
        return list(parse_qos(text))
    except Exception:   # noqa: BLE001 - a damaged record: no profiles rather than no bag
        return []


def _mcap_messages(files: list[Path], lost: list[str],
                   qos: dict[str, list]) -> Iterator[tuple[str, str, int, bytes]]:
    for f in files:
        scan = scan_mcap(f)
        if scan.lost:
            lost.append(f'{f.name}: {scan.lost}')
        for cid, (topic, _) in scan.channels.items():
            if topic not in qos or not qos[topic]:
                qos[topic] = offered_qos(scan.channel_qos.get(cid, ''))
        for cid, t, raw in scan.messages:
            topic, msgtype = scan.channels.get(cid, ('', ''))
            if msgtype:
                yield topic, msgtype, t, raw


def _sqlite_messages(files: list[Path],
                     qos: dict[str, list]) -> Iterator[tuple[str, str, int, bytes]]:
    for f in files:
        with sqlite3.connect(f'file:{f}?mode=ro', uri=True) as db:
            columns = {row[1] for row in db.execute('PRAGMA table_info(topics)')}
            offered = 'offered_qos_profiles' if 'offered_qos_profiles' in columns else "''"
            topics = {}
            for i, name, kind, text in db.execute(
                    f'SELECT id, name, type, {offered} FROM topics'):
                topics[i] = (name, kind)
                qos[name] = qos.get(name) or offered_qos(text or '')
            for tid, t, raw in db.execute(
                    'SELECT topic_id, timestamp, data FROM messages ORDER BY timestamp'):
                yield (*topics[tid], t, bytes(raw))


def repair_bag(path: str | Path) -> tuple[Path, int, list[str]]:
    """
    Rewrite a bag without ``metadata.yaml`` as a complete one.

    Return (damaged copy, messages kept, what each cut-short file lost). The bag
    directory is moved to ``<dir>.damaged`` first and the complete bag written in its
    place, so nothing is lost if the rewrite fails.
    """
    path = Path(path)
    if not path.is_dir():
        raise BagError(f'{path}: not a bag directory')
    if (path / 'metadata.yaml').is_file():
        raise BagError(f'{path}: has metadata.yaml already (a complete bag)')
    mcap, db3 = sorted(path.glob('*.mcap')), sorted(path.glob('*.db3'))
    if not mcap and not db3:
        raise BagError(f'{path}: not a bag (no .mcap or .db3 file)')
    damaged = path.with_name(path.name + '.damaged')
    if damaged.exists():
        raise BagError(f'{damaged}: exists already; move it away first')
    path.rename(damaged)
    lost: list[str] = []
    qos: dict[str, list] = {}       # topic -> the QoS its publishers offered (the MCAP's)
    messages = (_mcap_messages(sorted(damaged.glob('*.mcap')), lost, qos) if mcap
                else _sqlite_messages(sorted(damaged.glob('*.db3')), qos))
    bag = BagWriter(path, 'mcap' if mcap else 'sqlite3')
    n = 0
    try:
        for topic, msgtype, t, raw in sorted(messages, key=lambda m: m[2]):
            # kept: a latched /tf_static or robot_description replays latched again
            bag.add_topic(topic, msgtype, qos.get(topic, []))
            bag.write(topic, t, raw)
            n += 1
    finally:
        bag.close()
    return damaged, n, lost
