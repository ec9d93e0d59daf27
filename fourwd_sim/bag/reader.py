"""Reading bags: rosbags for complete bags, the ``mcap`` package for ones cut short."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO, Iterable
import warnings

from .writer import TYPESTORE
from ..errors import FourWDError


class BagError(FourWDError):
    """Not a bag, an empty bag, or a bag without the topics asked for."""


MCAP_MAGIC = b'\x89MCAP0\r\n'


class BagCutShortWarning(UserWarning):
    """A bag file ends inside a record: what followed its last complete chunk is lost."""


@dataclass(frozen=True)
class McapScan:
    """What an MCAP file holds, read front to back (also one whose writer was killed)."""

    channels: dict[int, tuple[str, str]]          #: id -> (topic, message type)
    messages: list[tuple[int, int, bytes]]        #: (channel id, log time ns, CDR data)
    schemas: dict[int, tuple[str, str, str]]      #: id -> (name, encoding, text)
    lost: str | None                              #: what was cut off; None: nothing
    lost_bytes: int = 0                           #: bytes after the last complete record
    #: id -> the channel's offered QoS as rosbag2 stores it (YAML text; '' if none)
    channel_qos: dict[int, str] = field(default_factory=dict)


class _Counting:
    """A file that counts the bytes read from it (where the last complete record ended)."""

    def __init__(self, f: BinaryIO) -> None:
        self._f = f
        self.count = 0

    def read(self, n: int = -1) -> bytes:
        data = self._f.read(n)
        self.count += len(data)
        return data


def scan_mcap(path: Path) -> McapScan:
    """
    Read every record of an MCAP file with the ``mcap`` package (lz4 and zstd chunks too).

    Reads from the start and stops at the first record that is incomplete or damaged, so a
    file whose writer was killed yields everything up to its last complete chunk;
    :attr:`McapScan.lost` then says how many bytes after it were lost (None when the file
    ends after a complete record, with or without its footer).
    """
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

    size = path.stat().st_size
    channels: dict[int, tuple[str, str]] = {}
    messages: list[tuple[int, int, bytes]] = []
    schemas: dict[int, tuple[str, str, str]] = {}
    qos: dict[int, str] = {}
    lost = None
    with path.open('rb') as f:
        if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise BagError(f'{path}: not an MCAP file')
        f.seek(0)
        counting = _Counting(f)
        # a length beyond the file is a record cut short, not a reason to allocate 4 GiB
        reader = StreamReader(counting, validate_crcs=True, record_size_limit=size)
        complete = 0
        try:
            for rec in reader.records:
                complete = counting.count
                if isinstance(rec, Schema):
                    schemas[rec.id] = (rec.name, rec.encoding, rec.data.decode())
                elif isinstance(rec, Channel):
                    channels[rec.id] = (rec.topic, schemas.get(rec.schema_id, ('',))[0])
                    qos[rec.id] = rec.metadata.get('offered_qos_profiles', '')
                elif isinstance(rec, Message):
                    messages.append((rec.channel_id, rec.log_time, bytes(rec.data)))
        except Exception as exc:  # noqa: BLE001 - any damage ends the readable part
            if size > complete:
                lost = (f'{size - complete} bytes after the last complete record (offset '
                        f'{complete}) are lost: {type(exc).__name__}')
    # a writer stopped between records (SIGKILL after a flush) leaves no footer, loses nothing
    return McapScan(channels, messages, schemas, lost, size - complete if lost else 0, qos)


def mcap_schemas(path: Path) -> dict[str, tuple[str, str]]:
    """{topic: (schema encoding, schema text)} of an MCAP file (what Foxglove decodes by)."""
    scan = scan_mcap(path)
    by_name = {name: (encoding, text) for name, encoding, text in scan.schemas.values()}
    return {topic: by_name.get(msgtype, ('', '')) for topic, msgtype in scan.channels.values()}


def deserialize(raw: bytes, msgtype: str):
    """
    Deserialize one CDR message; tolerate the 4 bytes of padding rclpy and Fast DDS add.

    A message that ends in an empty sequence (a JointState without efforts, as
    ``wheel_encoders``) is serialized 4 bytes longer than its content, one that ends in
    two after a double (a JointState of positions alone) 8 bytes; rosbags (0.11) refuses
    the size. Only whole padding words are dropped: any other mismatch still raises.
    """
    try:
        return TYPESTORE.deserialize_cdr(raw, msgtype)
    except Exception as exc:  # noqa: BLE001 - rosbags' SerdeError has no stable import
        if 'size mismatch' not in str(exc) or len(raw) < 12:
            raise
        try:
            return TYPESTORE.deserialize_cdr(raw[:-4], msgtype)
        except Exception as again:  # noqa: BLE001 - as above
            if 'size mismatch' not in str(again):
                raise
            return TYPESTORE.deserialize_cdr(raw[:-8], msgtype)


def read_bag_sequence(path: str | Path, topics: Iterable[str] | None = None) -> list[tuple]:
    """
    Every message as (topic, receive time ns, message), in the order the bag holds them.

    Time order, and messages logged at the same time in the order they were written (the
    order the recorder received them: on sim time a command and the state it answers can
    share a receive time). Raises :class:`BagError` (one line) as :func:`read_bag`.
    """
    path = Path(path)
    wanted = set(topics) if topics is not None else None
    if not path.exists():
        raise BagError(f'{path}: no such bag')
    if path.is_file() and path.suffix == '.mcap':
        path = path.parent
    if not path.is_dir():
        raise BagError(f'{path}: not a bag directory')
    out: list[tuple] = []
    if (path / 'metadata.yaml').is_file():
        from rosbags.rosbag2 import Reader
        try:
            with Reader(path) as reader:
                conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
                for conn, t, raw in reader.messages(connections=conns):
                    out.append((conn.topic, t, deserialize(raw, conn.msgtype)))
        except BagError:
            raise
        except Exception as exc:  # noqa: BLE001 - any reader failure: one line
            raise BagError(f'{path}: cannot read bag ({type(exc).__name__}: {exc})') from None
    else:
        files = sorted(path.glob('*.mcap'))
        if not files:
            raise BagError(f'{path}: not a bag (no metadata.yaml and no .mcap file)')
        for f in files:
            scan = scan_mcap(f)
            if scan.lost:
                warnings.warn(f'{f}: cut short, {scan.lost}', BagCutShortWarning, stacklevel=3)
            for cid, t, raw in scan.messages:
                topic, msgtype = scan.channels.get(cid, ('', ''))
                if not msgtype or (wanted is not None and topic not in wanted):
                    continue
                out.append((topic, t, deserialize(raw, msgtype)))
        out.sort(key=lambda item: item[1])        # stable: ties as written
    if not out:
        raise BagError(f'{path}: bag is empty' + (f' (no {sorted(wanted)})' if wanted else ''))
    return out


def bag_topics(path: str | Path) -> list[str] | None:
    """
    Return the topics a bag with ``metadata.yaml`` declares, without reading a message.

    None where only reading it tells (an MCAP file without metadata, cut short).
    """
    path = Path(path)
    if path.is_file() and path.suffix == '.mcap':
        path = path.parent
    if not (path / 'metadata.yaml').is_file():
        return None
    from rosbags.rosbag2 import Reader
    try:
        with Reader(path) as reader:
            return [c.topic for c in reader.connections]
    except Exception as exc:  # noqa: BLE001 - any reader failure: one line
        raise BagError(f'{path}: cannot read bag ({type(exc).__name__}: {exc})') from None


def read_bag(path: str | Path, topics: Iterable[str] | None = None) -> dict[str, list]:
    """
    {topic: [(receive time ns, message), ...]} in time order.

    Messages are rosbags objects with the ROS field names. Raises
    :class:`BagError` (one line) for anything that is not a readable bag.
    """
    out: dict[str, list] = {}
    for topic, t, msg in read_bag_sequence(path, topics):
        out.setdefault(topic, []).append((t, msg))
    return out
