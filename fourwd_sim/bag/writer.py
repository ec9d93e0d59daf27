"""Bag writing with periodic flushes (bounded loss on SIGKILL)."""
from __future__ import annotations

from pathlib import Path

from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import get_typestore, Stores

from ..core.errors import FourWDError

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


class BagWriter:
    """
    Append raw CDR messages to a new rosbag2 directory.

    ``flush()`` closes the pending MCAP chunk and flushes the file, so a
    process killed with SIGKILL leaves everything up to its last flush
    readable (see :mod:`fourwd_sim.bag.reader`); a clean ``close()`` also
    writes the summary and ``metadata.yaml``.
    """

    def __init__(self, path: str | Path, storage: str = 'mcap') -> None:
        plugins = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}
        if storage not in plugins:
            raise FourWDError(f'storage: expected one of {sorted(plugins)}, got {storage!r}')
        self.path = Path(path)
        if self.path.exists():
            raise FourWDError(f'{self.path}: exists already; a bag is never overwritten')
        self._writer = Writer(self.path, version=9, storage_plugin=plugins[storage])
        self._writer.open()
        self._connections: dict[str, object] = {}
        self.counts: dict[str, int] = {}

    def add_topic(self, topic: str, msgtype: str) -> None:
        """Register a topic ('nav_msgs/msg/Odometry' style type name)."""
        if topic not in self._connections:
            self._connections[topic] = self._writer.add_connection(topic, msgtype,
                                                                   typestore=TYPESTORE)
            self.counts[topic] = 0

    def write(self, topic: str, timestamp_ns: int, data: bytes) -> None:
        """Append one serialized message."""
        self._writer.write(self._connections[topic], timestamp_ns, data)
        self.counts[topic] += 1

    def flush(self) -> None:
        """Make everything written so far durable on disk (MCAP storage)."""
        storage = self._writer.storage
        close_chunk = getattr(storage, 'close_chunk', None)
        chunk = getattr(storage, 'chunk', None)
        if close_chunk is not None and chunk is not None and chunk.bio.tell():
            close_chunk()
        bio = getattr(storage, 'bio', None)
        if bio is not None:
            bio.flush()

    def close(self) -> None:
        """Finish the bag (summary, metadata.yaml)."""
        self._writer.close()
