"""Reading bags: rosbags for complete bags, a scan for ones cut short by SIGKILL."""
from __future__ import annotations

from pathlib import Path
import struct
from typing import Iterable

from .writer import TYPESTORE
from ..errors import FourWDError


class BagError(FourWDError):
    """Not a bag, an empty bag, or a bag without the topics asked for."""


def _u16(b: bytes, o: int) -> tuple[int, int]:
    return struct.unpack_from('<H', b, o)[0], o + 2


def _u32(b: bytes, o: int) -> tuple[int, int]:
    return struct.unpack_from('<I', b, o)[0], o + 4


def _u64(b: bytes, o: int) -> tuple[int, int]:
    return struct.unpack_from('<Q', b, o)[0], o + 8


def _str(b: bytes, o: int) -> tuple[str, int]:
    n, o = _u32(b, o)
    return b[o:o + n].decode(), o + n


def scan_mcap(path: Path) -> tuple[dict[int, tuple[str, str]], list[tuple[int, int, bytes]]]:
    """
    Channels {id: (topic, msgtype)} and messages [(channel, log_time, data)].

    Reads records from the start and stops at the first incomplete one, so a
    file whose writer was killed yields everything up to its last flush.
    Only uncompressed chunks are read (the recorder writes those).
    """
    channels, messages, _ = _scan(path)
    return channels, messages


def mcap_schemas(path: Path) -> dict[str, tuple[str, str]]:
    """{topic: (schema encoding, schema text)} of an MCAP file (what Foxglove decodes by)."""
    channels, _, schemas = _scan(path)
    by_name = {name: (encoding, text) for name, encoding, text in schemas.values()}
    return {topic: by_name.get(msgtype, ('', '')) for topic, msgtype in channels.values()}


def _scan(path: Path) -> tuple[dict[int, tuple[str, str]], list[tuple[int, int, bytes]],
                               dict[int, tuple[str, str, str]]]:
    data = path.read_bytes()
    if not data.startswith(b'\x89MCAP0\r\n'):
        raise BagError(f'{path}: not an MCAP file')
    schemas: dict[int, str] = {}
    full: dict[int, tuple[str, str, str]] = {}
    channels: dict[int, tuple[str, str]] = {}
    messages: list[tuple[int, int, bytes]] = []

    def records(buf: bytes, start: int) -> Iterable[tuple[int, bytes]]:
        o = start
        while o + 9 <= len(buf):
            op = buf[o]
            (n,) = struct.unpack_from('<Q', buf, o + 1)
            if o + 9 + n > len(buf):
                return              # truncated record: the writer died here
            yield op, buf[o + 9:o + 9 + n]
            o += 9 + n

    def handle(op: int, rec: bytes) -> None:
        if op == 0x03:                                  # Schema
            sid, o = _u16(rec, 0)
            name, o = _str(rec, o)
            schemas[sid] = name
            encoding, o = _str(rec, o)
            text, o = _str(rec, o)
            full[sid] = (name, encoding, text)
        elif op == 0x04:                                # Channel
            cid, o = _u16(rec, 0)
            sid, o = _u16(rec, o)
            topic, o = _str(rec, o)
            channels[cid] = (topic, schemas.get(sid, ''))
        elif op == 0x05:                                # Message
            cid, o = _u16(rec, 0)
            _, o = _u32(rec, o)
            log_time, o = _u64(rec, o)
            _, o = _u64(rec, o)
            messages.append((cid, log_time, rec[o:]))
        elif op == 0x06:                                # Chunk
            o = 8 + 8 + 8 + 4
            compression, o = _str(rec, o)
            size, o = _u64(rec, o)
            if compression:
                return
            inner = rec[o:o + size]
            for iop, irec in records(inner, 0):
                handle(iop, irec)

    for op, rec in records(data, 8):
        handle(op, rec)
    return channels, messages, full


def read_bag(path: str | Path, topics: Iterable[str] | None = None) -> dict[str, list]:
    """
    {topic: [(receive time ns, message), ...]} in time order.

    Messages are rosbags objects with the ROS field names. Raises
    :class:`BagError` (one line) for anything that is not a readable bag.
    """
    path = Path(path)
    wanted = set(topics) if topics is not None else None
    if not path.exists():
        raise BagError(f'{path}: no such bag')
    if path.is_file() and path.suffix == '.mcap':
        path = path.parent
    if not path.is_dir():
        raise BagError(f'{path}: not a bag directory')
    out: dict[str, list] = {}
    if (path / 'metadata.yaml').is_file():
        from rosbags.rosbag2 import Reader
        try:
            with Reader(path) as reader:
                conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
                for conn, t, raw in reader.messages(connections=conns):
                    out.setdefault(conn.topic, []).append(
                        (t, TYPESTORE.deserialize_cdr(raw, conn.msgtype)))
        except BagError:
            raise
        except Exception as exc:  # noqa: BLE001 - any reader failure: one line
            raise BagError(f'{path}: cannot read bag ({type(exc).__name__}: {exc})') from None
    else:
        files = sorted(path.glob('*.mcap'))
        if not files:
            raise BagError(f'{path}: not a bag (no metadata.yaml and no .mcap file)')
        for f in files:
            channels, messages = scan_mcap(f)
            for cid, t, raw in messages:
                topic, msgtype = channels.get(cid, ('', ''))
                if not msgtype or (wanted is not None and topic not in wanted):
                    continue
                out.setdefault(topic, []).append((t, TYPESTORE.deserialize_cdr(raw, msgtype)))
        for v in out.values():
            v.sort(key=lambda item: item[0])
    if not out:
        raise BagError(f'{path}: bag is empty' + (f' (no {sorted(wanted)})' if wanted else ''))
    return out
