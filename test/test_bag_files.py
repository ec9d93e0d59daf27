"""Bag files without a running graph: MCAP chunks of every compression, cut short; fences."""
from __future__ import annotations

from pathlib import Path

from fourwd_sim.bag.reader import BagCutShortWarning, read_bag, scan_mcap
from fourwd_sim.bag.repair import repair_bag
from fourwd_sim.bag.writer import BagWriter, TYPESTORE
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
import pytest

N = 3000
TOPIC, MSGTYPE = '/numbers', 'std_msgs/msg/Float64'


def _cdr(k: int) -> bytes:
    msg = TYPESTORE.types[MSGTYPE](data=float(k))
    return bytes(TYPESTORE.serialize_cdr(msg, MSGTYPE))


def write_chunked(path: Path, compression: CompressionType) -> Path:
    """Write a whole MCAP file in many small chunks, as a recorder writes; return it."""
    path.mkdir()
    f = path / 'bag_0.mcap'
    with f.open('wb') as out:
        w = Writer(out, chunk_size=2048, compression=compression)
        w.start(profile='ros2', library='test')
        sid = w.register_schema(MSGTYPE, 'ros2msg', b'float64 data')
        cid = w.register_channel(TOPIC, 'cdr', sid)
        for k in range(N):
            w.add_message(cid, log_time=1_000_000 * k, data=_cdr(k), publish_time=1_000_000 * k)
        w.finish()
    return f


def cut_inside_a_chunk(f: Path) -> int:
    """Cut the file in the middle of a chunk; return how many messages came before it."""
    with f.open('rb') as src:
        chunks = make_reader(src).get_summary().chunk_indexes
    assert len(chunks) > 10
    victim = chunks[len(chunks) // 2]
    data = f.read_bytes()
    f.write_bytes(data[:victim.chunk_start_offset + victim.chunk_length // 2])
    before = chunks[len(chunks) // 2 - 1]
    return before.message_end_time // 1_000_000 + 1


COMPRESSIONS = [CompressionType.LZ4, CompressionType.ZSTD, CompressionType.NONE]


@pytest.mark.parametrize('compression', COMPRESSIONS, ids=lambda c: c.name.lower())
def test_a_whole_chunked_file_without_metadata_reads_completely(tmp_path, compression) -> None:
    f = write_chunked(tmp_path / 'bag', compression)
    scan = scan_mcap(f)
    assert scan.lost is None and len(scan.messages) == N
    got = [m.data for _, m in read_bag(tmp_path / 'bag')[TOPIC]]
    assert got == [float(k) for k in range(N)]


@pytest.mark.parametrize('compression', COMPRESSIONS, ids=lambda c: c.name.lower())
def test_a_file_cut_mid_chunk_reads_to_the_last_complete_chunk(tmp_path, compression) -> None:
    f = write_chunked(tmp_path / 'bag', compression)
    size = f.stat().st_size
    kept = cut_inside_a_chunk(f)
    assert 0 < kept < N
    scan = scan_mcap(f)
    assert [t for _, t, _ in scan.messages] == [1_000_000 * k for k in range(kept)]
    assert scan.lost is not None and 'bytes after the last complete record' in scan.lost
    assert 0 < scan.lost_bytes < size and scan.lost.startswith(f'{scan.lost_bytes} bytes')
    with pytest.warns(BagCutShortWarning, match='cut short'):
        got = [m.data for _, m in read_bag(tmp_path / 'bag')[TOPIC]]
    assert got == [float(k) for k in range(kept)]


def test_a_file_stopped_between_records_loses_nothing(tmp_path) -> None:
    # a SIGKILL right after a flush: complete chunks, no summary and no footer
    f = write_chunked(tmp_path / 'bag', CompressionType.LZ4)
    with f.open('rb') as src:
        chunks = make_reader(src).get_summary().chunk_indexes
    end = chunks[3].chunk_start_offset + chunks[3].chunk_length
    f.write_bytes(f.read_bytes()[:end])
    scan = scan_mcap(f)
    assert scan.lost is None and scan.lost_bytes == 0
    assert len(scan.messages) == chunks[3].message_end_time // 1_000_000 + 1


def test_repair_of_a_cut_zstd_bag_keeps_every_complete_chunk(tmp_path) -> None:
    f = write_chunked(tmp_path / 'bag', CompressionType.ZSTD)
    kept = cut_inside_a_chunk(f)
    _, n, lost = repair_bag(tmp_path / 'bag')
    assert n == kept and len(lost) == 1 and lost[0].startswith('bag_0.mcap: ')
    assert (tmp_path / 'bag' / 'metadata.yaml').is_file()      # complete: rosbags reads it
    got = [m.data for _, m in read_bag(tmp_path / 'bag')[TOPIC]]
    assert got == [float(k) for k in range(kept)]


def test_not_an_mcap_file_is_one_line(tmp_path) -> None:
    from fourwd_sim.bag.reader import BagError

    (tmp_path / 'bag').mkdir()
    (tmp_path / 'bag' / 'x.mcap').write_bytes(b'PK\x03\x04 not mcap at all')
    with pytest.raises(BagError, match='not an MCAP file'):
        read_bag(tmp_path / 'bag')


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_the_rosbags_storage_internals_the_writer_uses_are_there(tmp_path, storage) -> None:
    # BagWriter.flush/close reach into rosbags' storage plugin: an update that renames
    # them must fail here, not lose a flush silently
    bag = BagWriter(tmp_path / 'bag', storage)
    try:
        s = bag._writer.storage
        assert callable(s.close)
        if storage == 'mcap':
            assert callable(s.close_chunk) and hasattr(s.chunk.bio, 'tell')
            assert callable(s.bio.flush)
        else:
            assert callable(s.conn.commit)
        bag.add_topic(TOPIC, MSGTYPE)
        bag.write(TOPIC, 1, _cdr(1))
        bag.flush()
    finally:
        bag.close()
    assert [m.data for _, m in read_bag(tmp_path / 'bag')[TOPIC]] == [1.0]


def test_a_joint_state_of_positions_alone_as_rclpy_serializes_it_is_read(tmp_path) -> None:
    # a car's measured steering angle: one position, no velocities, no efforts; rclpy's
    # CDR is 8 bytes longer than its content
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    raw = serialize_message(JointState(name=['steering_joint'], position=[0.1]))
    with pytest.raises(Exception, match='size mismatch'):
        TYPESTORE.deserialize_cdr(raw[:-4], 'sensor_msgs/msg/JointState')
    bag = BagWriter(tmp_path / 'steer')
    bag.add_topic('/joint_states', 'sensor_msgs/msg/JointState')
    bag.write('/joint_states', 1, raw)
    bag.close()
    (_, got), = read_bag(tmp_path / 'steer')['/joint_states']
    assert list(got.position) == [0.1] and list(got.velocity) == list(got.effort) == []


def test_a_joint_state_without_efforts_as_rclpy_serializes_it_is_read(tmp_path) -> None:
    # wheel_encoders: positions and velocities, no efforts; rclpy's CDR is 4 bytes longer
    # than its content and rosbags refused the size ("CDR message size mismatch")
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    msg = JointState(name=['a', 'b', 'c', 'd'], position=[1.0] * 4, velocity=[2.5] * 4)
    raw = serialize_message(msg)
    with pytest.raises(Exception, match='size mismatch'):
        TYPESTORE.deserialize_cdr(raw, 'sensor_msgs/msg/JointState')   # the fence's cause
    bag = BagWriter(tmp_path / 'enc')
    bag.add_topic('/wheel_encoders', 'sensor_msgs/msg/JointState')
    bag.write('/wheel_encoders', 1, raw)
    bag.close()
    (_, got), = read_bag(tmp_path / 'enc')['/wheel_encoders']
    assert list(got.velocity) == [2.5] * 4 and list(got.effort) == []
    bad = bytearray(raw)
    bad[-8:-4] = b'\x09\x00\x00\x00'                   # 9 efforts: more than there are
    bag = BagWriter(tmp_path / 'bad')
    bag.add_topic('/wheel_encoders', 'sensor_msgs/msg/JointState')
    bag.write('/wheel_encoders', 1, bytes(bad))
    bag.close()
    with pytest.raises(Exception):
        read_bag(tmp_path / 'bad')                     # other mismatches still refused
