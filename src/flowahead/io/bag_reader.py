"""Reading one or several ROS bags (ROS1 .bag, ROS2 sqlite3 or MCAP) as one time-ordered stream.

Each path is opened with its own ``rosbags`` AnyReader, so split pieces of a run may even
mix formats; their messages are merged by receive time. Every failure of the underlying
readers (missing file, truncated or corrupt data, unknown types) surfaces as one
:class:`BagError` naming the bag.
"""

from __future__ import annotations

import heapq
import os
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import ExitStack
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from types import TracebackType
from typing import Any

from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from flowahead.errors import BagError
from flowahead.io.bag_messages import EXTRA_MSG_DEFINITIONS


@cache
def default_typestore() -> Typestore:
    """Typestore for bags without embedded definitions: latest ROS2 plus robot bumpers."""
    store = get_typestore(Stores.LATEST)
    for name, text in EXTRA_MSG_DEFINITIONS.items():
        store.register(get_types_from_msg(text, name))
    return store


@dataclass(frozen=True)
class BagMessage:
    """One message as recorded: receive time (ns), topic, type and its lazy decoding."""

    time_ns: int
    topic: str
    msgtype: str
    decode: Callable[[], Any]


def _describe(exc: BaseException) -> str:
    """One line: the reader's message, prefixed by the error type unless rosbags' own."""
    text = " ".join(str(exc).split())
    name = type(exc).__name__
    if name in ("AnyReaderError", "ReaderError") and text:
        return text
    return f"{name}: {text}" if text else name


def _is_bag_path(path: Path) -> bool:
    """Whether the path looks like something rosbags reads (a file or a ROS2 folder)."""
    return path.is_file() or (path.is_dir() and (path / "metadata.yaml").exists())


class BagSet:
    """Several bags read as consecutive pieces of one run (a context manager).

    Parameters
    ----------
    paths : sequence of path-like
        ROS1 ``.bag`` files, ROS2 bag folders (with ``metadata.yaml``) or bare ROS2
        storage files (``.db3``, ``.mcap``).

    Raises
    ------
    BagError
        A path does not exist, or a bag cannot be opened.
    """

    def __init__(self, paths: Sequence[str | os.PathLike[str]]) -> None:
        if not paths:
            raise BagError("no bag given")
        # A ROS2 bag may be named by its metadata.yaml as well as by its folder.
        self.paths = [Path(p).parent if Path(p).name == "metadata.yaml" else Path(p) for p in paths]
        for path in self.paths:
            if not path.exists():
                raise BagError(f"bag not found: {path}")
            if not _is_bag_path(path):
                raise BagError(f"{path}: not a bag (a folder needs a metadata.yaml)")
        self._stack = ExitStack()
        self._readers: list[tuple[Path, AnyReader]] = []

    def __enter__(self) -> BagSet:
        try:
            for path in self.paths:
                try:  # the constructor already refuses a file of an unknown format
                    reader = AnyReader([path], default_typestore=default_typestore())
                    reader.open()
                except Exception as exc:
                    raise BagError(
                        f"{path}: cannot read bag, truncated, corrupt or not a bag "
                        f"({_describe(exc)})"
                    ) from None
                self._stack.callback(reader.close)
                self._readers.append((path, reader))
        except BaseException:
            self._stack.close()
            raise
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._readers.clear()
        self._stack.close()

    def topics(self) -> dict[str, str]:
        """Topic name -> message type over all bags.

        Raises
        ------
        BagError
            A topic has different types in different bags.
        """
        found: dict[str, tuple[str, Path]] = {}
        for path, reader in self._readers:
            for con in reader.connections:
                seen = found.setdefault(con.topic, (con.msgtype, path))
                if seen[0] != con.msgtype:
                    raise BagError(
                        f"topic '{con.topic}' has type '{seen[0]}' in {seen[1]} "
                        f"but '{con.msgtype}' in {path}"
                    )
        return {topic: msgtype for topic, (msgtype, _) in sorted(found.items())}

    def message_count(self, topics: Iterable[str]) -> int:
        """Number of messages on ``topics`` over all bags (from the bags' indexes)."""
        wanted = set(topics)
        return sum(
            con.msgcount for _, r in self._readers for con in r.connections if con.topic in wanted
        )

    def messages(self, topics: Iterable[str]) -> Iterator[BagMessage]:
        """Messages on ``topics`` from every bag, in receive-time order.

        Raises
        ------
        BagError
            While iterating: truncated or corrupt data, or a type without definition.
        """
        wanted = set(topics)
        streams = [self._read(path, reader, wanted) for path, reader in self._readers]
        # Ties keep bag order (heapq.merge is stable), so split pieces stay in sequence.
        return heapq.merge(*streams, key=lambda m: m.time_ns)

    def _read(self, path: Path, reader: AnyReader, wanted: set[str]) -> Iterator[BagMessage]:
        connections = [c for c in reader.connections if c.topic in wanted]
        if not connections:
            return
        _register_missing_types(reader, {c.msgtype for c in connections})

        def decoder(raw: bytes, msgtype: str, topic: str, time_ns: int) -> Callable[[], Any]:
            def decode() -> Any:
                try:
                    return reader.deserialize(raw, msgtype)
                except Exception as exc:
                    raise BagError(
                        f"{path}: cannot decode '{msgtype}' on '{topic}' at "
                        f"{time_ns} ns ({_describe(exc)})"
                    ) from None

            return decode

        try:
            for con, time_ns, raw in reader.messages(connections=connections):
                yield BagMessage(
                    time_ns, con.topic, con.msgtype, decoder(raw, con.msgtype, con.topic, time_ns)
                )
        except BagError:
            raise
        except Exception as exc:  # every reader failure is a bad bag, whatever its type
            raise BagError(
                f"{path}: cannot read bag, truncated or corrupt ({_describe(exc)})"
            ) from None


def _register_missing_types(reader: AnyReader, msgtypes: set[str]) -> None:
    """Give the reader definitions for types its bag does not embed (from the defaults).

    AnyReader falls back to a default typestore only when a bag embeds no definition at
    all; bags that embed some (e.g. standard types but not a robot's bumper) need this.
    """
    store = reader.typestore
    if all(t in store.fielddefs for t in msgtypes):
        return
    # Nested types (headers, vectors) must come too; add every default the bag lacks.
    defaults = default_typestore().fielddefs
    store.register({k: v for k, v in defaults.items() if k not in store.fielddefs})
