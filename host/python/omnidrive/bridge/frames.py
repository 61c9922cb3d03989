"""Camera-frame sources for :class:`~.env.OmniRobotCanEnv`.

A frame source is any callable ``source(state) -> numpy.ndarray`` (H×W×3 uint8) that
returns the newest camera image; the robot state is passed so a source may render
from the pose (a synthetic source) or ignore it (a camera).

:class:`UnixFrameSocket` receives the simulator's frames in the firmware's wire
format (``runtime/firmware/src/frame_header.rs``: a 40-byte ``ODFM`` version-1
header + RGB8 payload per frame) on a Unix stream socket it listens on, exactly like
the firmware's socket frame source, so the simulator can feed the firmware and the
host the same images.
"""

from __future__ import annotations

import os
import socket
import struct
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

MAGIC = b"ODFM"
VERSION = 1
HEADER_LEN = 40
MAX_SIDE = 4096
PIXEL_RGB8 = 1
_HEADER = struct.Struct("<4sHHIHHB7xQQ")


class FrameError(Exception):
    """A frame header is malformed (message says which field and what was expected)."""


@dataclass(frozen=True)
class FrameHeader:
    width: int
    height: int
    sequence: int
    timestamp_us: int
    pixel_format: int = PIXEL_RGB8

    @property
    def payload_len(self) -> int:
        return self.width * self.height * 3

    def encode(self) -> bytes:
        return _HEADER.pack(MAGIC, VERSION, HEADER_LEN, self.payload_len, self.width, self.height,
                            self.pixel_format, self.sequence, self.timestamp_us)


def decode_header(b: bytes) -> FrameHeader:
    """Validates and decodes a version-1 header (same checks as the firmware's)."""
    if len(b) < HEADER_LEN:
        raise FrameError(f"header is {len(b)} bytes, expected {HEADER_LEN}")
    magic, ver, hlen, plen, w, h, fmt, seq, ts = _HEADER.unpack(b[:HEADER_LEN])
    if magic != MAGIC:
        raise FrameError(f"magic {magic!r}, expected {MAGIC!r}: not an omnidrive frame stream")
    if ver != VERSION:
        raise FrameError(f"header version {ver}, this reader knows version {VERSION}")
    if hlen != HEADER_LEN:
        raise FrameError(f"header_len {hlen}, expected {HEADER_LEN}")
    if fmt != PIXEL_RGB8:
        raise FrameError(f"pixel format {fmt}, only 1 (RGB8) is defined")
    if not (1 <= w <= MAX_SIDE and 1 <= h <= MAX_SIDE):
        raise FrameError(f"size {w}x{h} outside 1..={MAX_SIDE}")
    hdr = FrameHeader(w, h, seq, ts, fmt)
    if plen != hdr.payload_len:
        raise FrameError(f"payload_len {plen}, expected {w}*{h}*3 = {hdr.payload_len}")
    return hdr


def encode_frame(image: np.ndarray, sequence: int, timestamp_us: int) -> bytes:
    """Header + payload for an H×W×3 uint8 image (what a producer writes)."""
    img = np.ascontiguousarray(image, dtype=np.uint8)
    if img.ndim != 3 or img.shape[2] != 3:
        raise FrameError(f"image shape {img.shape}, expected (H, W, 3)")
    return FrameHeader(img.shape[1], img.shape[0], sequence, timestamp_us).encode() + img.tobytes()


def _read_exact(conn: socket.socket, n: int) -> Optional[bytes]:
    buf = bytearray()
    while len(buf) < n:
        chunk = conn.recv(n - len(buf))
        if not chunk:
            return None
        buf += chunk
    return bytes(buf)


class UnixFrameSocket:
    """Listens on `path`, accepts one producer at a time, keeps the newest frame.

    Call it as a frame source: ``source(state)`` waits up to `timeout` s for a frame
    newer than the one returned last (so each env step sees a fresh image) and
    returns it as an H×W×3 uint8 array. A producer that sends a bad header is
    dropped (a byte stream cannot be resynchronised) and counted in ``bad_headers``.
    """

    def __init__(self, path: os.PathLike | str, timeout: float = 2.0) -> None:
        self.path = Path(path)
        self.timeout = timeout
        if self.path.exists() and self.path.is_socket():
            self.path.unlink()
        self._srv = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self._srv.bind(str(self.path))
        self._srv.listen(1)
        self._srv.settimeout(0.1)
        self._cond = threading.Condition()
        self._latest: Optional[tuple[FrameHeader, np.ndarray]] = None
        self._returned_seq: Optional[int] = None
        self.bad_headers = 0
        self.frames = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="omnidrive-frames", daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self._srv.accept()
            except (socket.timeout, OSError):
                continue
            with conn:
                conn.settimeout(0.5)
                while not self._stop.is_set():
                    try:
                        raw = _read_exact(conn, HEADER_LEN)
                        if raw is None:
                            break
                        hdr = decode_header(raw)
                        payload = _read_exact(conn, hdr.payload_len)
                        if payload is None:
                            break
                    except socket.timeout:
                        continue
                    except FrameError:
                        self.bad_headers += 1
                        break
                    except OSError:
                        break
                    img = np.frombuffer(payload, dtype=np.uint8).reshape(hdr.height, hdr.width, 3)
                    with self._cond:
                        self._latest = (hdr, img)
                        self.frames += 1
                        self._cond.notify_all()

    def latest(self) -> Optional[tuple[FrameHeader, np.ndarray]]:
        with self._cond:
            return self._latest

    def __call__(self, state: object = None) -> np.ndarray:
        with self._cond:
            ok = self._cond.wait_for(
                lambda: self._latest is not None and self._latest[0].sequence != self._returned_seq,
                self.timeout)
            if not ok:
                raise TimeoutError(f"no new camera frame on {self.path} within {self.timeout} s; "
                                   "is the simulator's frame output pointed at this socket?")
            hdr, img = self._latest  # type: ignore[misc]
            self._returned_seq = hdr.sequence
            return img

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self._srv.close()
        try:
            self.path.unlink()
        except FileNotFoundError:
            pass

    def __enter__(self) -> "UnixFrameSocket":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
