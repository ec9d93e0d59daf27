"""Bags the tests write themselves: a recorded bag copied with what other tools do to it."""
from __future__ import annotations

from pathlib import Path
from typing import Callable

from fourwd_sim.bag.reader import read_bag
from fourwd_sim.bag.writer import BagWriter, TYPESTORE

#: convert(topic, log time ns, message) -> (message, its type) to write, or None to drop it
Convert = Callable[[str, int, object], tuple[object, str] | None]


def rewrite_bag(src: Path, dst: Path, names: dict[str, str | None] | None = None,
                convert: Convert | None = None, order=None) -> Path:
    """
    Copy a bag, renaming topics (None: dropped), converting messages, in another order.

    ``order(rows)`` reorders the (log time ns, topic, raw) rows before they are written.
    """
    names = names or {}
    rows = []
    types = {}
    for topic, msgs in read_bag(src).items():
        new = names.get(topic, topic)
        if new is None:
            continue
        for t, m in msgs:
            out = convert(topic, t, m) if convert else (m, m.__msgtype__)
            if out is None:
                continue
            msg, kind = out
            types[new] = kind
            rows.append((t, new, TYPESTORE.serialize_cdr(msg, kind)))
    if order is not None:
        rows = order(rows)
    bag = BagWriter(dst)
    for topic, kind in types.items():
        bag.add_topic(topic, kind)
    for t, topic, raw in rows:
        bag.write(topic, t, bytes(raw))
    bag.close()
    return dst
