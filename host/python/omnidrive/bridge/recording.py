"""Recording the bus: candump ``-L`` logs through python-can's own writers, and
conversion between the log formats python-can knows (``.log`` candump, ``.asc``
Vector ASC, ``.blf`` Vector BLF, ``.csv``, ...).

Why python-can's writers and not our own formatter: ``can.Logger("x.log")`` is the
``CanutilsLogWriter``, whose output ``can-utils`` (``canplayer``, ``log2asc``), cantools
(``cantools decode``) and the Rust side (``wheel-control``'s candump parser, checked by
``tests/tests/python_roundtrip.rs``) all read. The format is picked from the file
suffix, exactly as python-can does it.

Note on the format: python-can 4.6 appends a direction flag to each candump line,
``(1700000000.000000) vcan0 02D#000020C00000803E T`` (``T`` sent by this process,
``R`` received). ``candump -L`` itself does not write it; readers that split on
whitespace ignore it.
"""

from __future__ import annotations

import copy
import os
import threading
from pathlib import Path
from typing import Iterable, Iterator

import can

PathLike = str | os.PathLike


class RecordingError(Exception):
    """A log could not be written, read or converted (message says which and why)."""


def _check_suffix(path: Path, what: str) -> None:
    known = {".log", ".asc", ".blf", ".csv", ".trc", ".mf4", ".db", ".txt"}
    suffixes = "".join(path.suffixes[-2:]).lower()
    base = path.suffix.lower()
    if base == ".gz":
        base = Path(path.stem).suffix.lower()
    if base not in known:
        raise RecordingError(
            f"{what} {str(path)!r}: unknown log suffix {suffixes or '(none)'}; use .log (candump -L), "
            f".asc, .blf, .csv or .trc (optionally .gz)"
        )


class Recorder(can.Listener):
    """Writes every frame it is given to a log file, thread-safely.

    Use it as a listener on a :class:`can.Notifier` (``Robot.record(path)`` does this),
    or call :meth:`write` for frames this process sends: python-can's receive path
    never sees our own transmissions on most interfaces, so :class:`~.robot.Robot`
    hands each sent frame to its recorders itself, marked ``is_rx=False``.

    ``channel`` is the interface name written for frames that carry none (candump
    needs one); ``vcan0`` by default, as on the HIL bus. With ``force_channel`` every
    frame is written under ``channel`` (a log of one bus, whatever python-can's
    interface calls it, e.g. a ``virtual`` bus's random channel name).
    """

    def __init__(self, path: PathLike, channel: str = "vcan0", force_channel: bool = False) -> None:
        self.path = Path(path)
        self.channel = channel
        self.force_channel = force_channel
        _check_suffix(self.path, "recording")
        try:
            if self.path.suffix.lower() == ".log":
                self._writer = can.Logger(self.path, channel=channel)
            else:
                self._writer = can.Logger(self.path)
        except OSError as e:
            raise RecordingError(f"cannot open {str(self.path)!r} for writing: {e}") from e
        self._lock = threading.Lock()
        self._closed = False
        self._last_t: float | None = None
        self.count = 0

    def write(self, msg: can.Message) -> None:
        """Appends one frame (ignored after :meth:`stop`)."""
        with self._lock:
            if self._closed:
                return
            if self.force_channel and msg.channel != self.channel:
                msg = copy.copy(msg)
                msg.channel = self.channel
            # Sent and received frames reach us from different threads with their own
            # stamps; keep the file monotonic (canplayer replays by timestamp).
            if self._last_t is not None and (msg.timestamp or 0.0) < self._last_t:
                msg = copy.copy(msg)
                msg.timestamp = self._last_t
            self._last_t = msg.timestamp
            self._writer.on_message_received(msg)
            self.count += 1

    def on_message_received(self, msg: can.Message) -> None:  # can.Listener
        self.write(msg)

    def stop(self) -> None:
        """Flushes and closes the file; safe to call twice."""
        with self._lock:
            if not self._closed:
                self._closed = True
                self._writer.stop()

    def __enter__(self) -> "Recorder":
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def read_log(path: PathLike) -> Iterator[can.Message]:
    """Yields the frames of any log python-can reads (format from the suffix)."""
    p = Path(path)
    _check_suffix(p, "log")
    if not p.is_file():
        raise RecordingError(f"log {str(p)!r} does not exist")
    try:
        reader = can.LogReader(p)
    except Exception as e:  # python-can raises ValueError/OSError/struct errors by format
        raise RecordingError(f"cannot read {str(p)!r}: {e}") from e
    try:
        yield from reader
    except Exception as e:
        raise RecordingError(f"{str(p)!r} is not a valid {p.suffix} log: {e}") from e
    finally:
        reader.stop()


def convert_log(src: PathLike, dst: PathLike, channel: str = "vcan0") -> int:
    """Converts a log between formats (``x.log`` → ``x.asc`` / ``x.blf`` / ...), by suffix.

    Returns the number of frames written. Timestamps, ids, id kind, RTR flag and data
    are kept; the ``.log`` writer needs an interface name for frames without one and
    uses ``channel``.
    """
    s, d = Path(src), Path(dst)
    if s.resolve() == d.resolve():
        raise RecordingError(f"source and destination are the same file {str(s)!r}")
    n = 0
    with Recorder(d, channel=channel) as rec:
        for msg in read_log(s):
            rec.write(msg)
            n += 1
    return n


def write_log(path: PathLike, messages: Iterable[can.Message], channel: str = "vcan0") -> int:
    """Writes frames to a log file; returns how many."""
    with Recorder(path, channel=channel) as rec:
        for m in messages:
            rec.write(m)
        return rec.count
