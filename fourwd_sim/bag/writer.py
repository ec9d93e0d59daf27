"""Bag writing with periodic flushes (bounded loss on SIGKILL), as Jazzy's recorder writes."""
from __future__ import annotations

from pathlib import Path
from typing import Any, Iterable

from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness, QosReliability,
                                QosTime)
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import get_types_from_msg, get_typestore, Stores

from ..errors import FourWDError

#: The project's own copies of interfaces Jazzy's typestore lacks (ackermann_msgs).
INTERFACES = Path(__file__).resolve().parent.parent / 'interfaces'


def _typestore() -> Any:
    store = get_typestore(Stores.ROS2_JAZZY)
    extra: dict = {}
    for path in sorted(INTERFACES.glob('*/msg/*.msg')):
        name = f'{path.parent.parent.name}/msg/{path.stem}'
        if name not in store.types:
            extra.update(get_types_from_msg(path.read_text(), name))
    store.register(extra)
    return store


TYPESTORE = _typestore()
#: What ``ros2 bag record`` on Jazzy writes as ``ros_distro`` (rosbags writes its own name).
ROS_DISTRO = 'jazzy'
STORAGES = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}


def bag_qos(profile: Any) -> Qos:
    """
    Convert a publisher's QoS (an rclpy ``QoSProfile``, or its like) for the bag.

    The policy enums share rmw's numbering; durations are rclpy ``Duration``s.
    """
    def time(d: Any) -> QosTime:
        sec, nsec = divmod(int(d.nanoseconds), 1_000_000_000)
        return QosTime(sec, nsec)

    return Qos(QosHistory(int(profile.history)), int(profile.depth),
               QosReliability(int(profile.reliability)), QosDurability(int(profile.durability)),
               time(profile.deadline), time(profile.lifespan),
               QosLiveliness(int(profile.liveliness)), time(profile.liveliness_lease_duration),
               bool(profile.avoid_ros_namespace_conventions))


class BagWriter:
    """
    Append raw CDR messages to a new rosbag2 directory.

    ``flush()`` closes the pending MCAP chunk and flushes the file, so a
    process killed with SIGKILL leaves everything up to its last flush
    readable (see :mod:`fourwd_sim.bag.reader`); a clean ``close()`` also
    writes the summary and ``metadata.yaml``.
    """

    def __init__(self, path: str | Path, storage: str = 'mcap') -> None:
        if storage not in STORAGES:
            raise FourWDError(f'storage: expected one of {sorted(STORAGES)}, got {storage!r}')
        self.path = Path(path)
        if self.path.exists():
            raise FourWDError(f'{self.path}: exists already; a bag is never overwritten')
        self.storage = storage
        self._writer = Writer(self.path, version=9, storage_plugin=STORAGES[storage])
        try:
            self._writer.open()
        except OSError as exc:
            raise FourWDError(f'{self.path}: cannot create the bag ({exc.strerror})') from None
        self._connections: dict[str, object] = {}
        self.counts: dict[str, int] = {}

    def add_topic(self, topic: str, msgtype: str, qos: Iterable[Qos] = ()) -> None:
        """Register a topic ('nav_msgs/msg/Odometry' style type) with its publishers' QoS."""
        if topic not in self._connections:
            self._connections[topic] = self._writer.add_connection(
                topic, msgtype, typestore=TYPESTORE, offered_qos_profiles=list(qos))
            self.counts[topic] = 0

    def write(self, topic: str, timestamp_ns: int, data: bytes) -> None:
        """Append one serialized message."""
        self._writer.write(self._connections[topic], timestamp_ns, data)
        self.counts[topic] += 1

    def flush(self) -> None:
        """Make everything written so far durable on disk (MCAP chunk, sqlite3 commit)."""
        storage = self._writer.storage
        conn = getattr(storage, 'conn', None)
        if conn is not None:
            conn.commit()
        close_chunk = getattr(storage, 'close_chunk', None)
        chunk = getattr(storage, 'chunk', None)
        if close_chunk is not None and chunk is not None and chunk.bio.tell():
            close_chunk()
        bio = getattr(storage, 'bio', None)
        if bio is not None:
            bio.flush()

    def close(self) -> None:
        """Finish the bag (summary, metadata.yaml) as Jazzy's recorder would."""
        storage = self._writer.storage
        close_storage = storage.close

        def close_as_jazzy(version: int, metadata: str) -> None:
            # the metadata the storage keeps (MCAP record, sqlite3 table) names the distro
            close_storage(version, metadata.replace('ros_distro: rosbags',
                                                    f'ros_distro: {ROS_DISTRO}'))

        storage.close = close_as_jazzy
        self._writer.close()
        meta = self.path / 'metadata.yaml'
        meta.write_text(meta.read_text().replace('ros_distro: rosbags',
                                                 f'ros_distro: {ROS_DISTRO}'))
        if self.storage == 'sqlite3':
            import sqlite3

            with sqlite3.connect(next(self.path.glob('*.db3'))) as db:
                db.execute('UPDATE schema SET ros_distro = ?', (ROS_DISTRO,))
