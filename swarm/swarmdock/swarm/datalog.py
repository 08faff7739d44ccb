"""Data-log upload, sender side: a log cut into CRC-checked chunks, each resent until the aPad
acknowledges it. The receiver stores a chunk under (aMussel, log, index) with INSERT OR IGNORE
(``ledger.py``), so a resend after a cut link or a restart on either side is stored once:
at-least-once delivery plus an idempotent store is exactly once in the store.

Pure: the ``amussel`` service sends what :meth:`Upload.due` returns and feeds acks back.
"""

from __future__ import annotations

import base64
import zlib
from dataclasses import dataclass, field

#: base64 of 256 KiB is ~350 KB: well under the bus's 2 MB message limit
CHUNK_BYTES = 256 * 1024


@dataclass(frozen=True, slots=True)
class Chunk:
    index: int
    count: int
    data: bytes
    crc32: int

    @property
    def data_b64(self) -> str:
        return base64.b64encode(self.data).decode("ascii")


def split(data: bytes, chunk_bytes: int = CHUNK_BYTES) -> list[Chunk]:
    if chunk_bytes <= 0:
        raise ValueError("chunk_bytes must be positive")
    pieces = [data[i : i + chunk_bytes] for i in range(0, len(data), chunk_bytes)] or [b""]
    return [Chunk(i, len(pieces), p, zlib.crc32(p)) for i, p in enumerate(pieces)]


def check(data_b64: str, crc32: int) -> bytes:
    """The chunk's bytes, or ValueError naming what is wrong."""
    try:
        data = base64.b64decode(data_b64, validate=True)
    except ValueError as exc:
        raise ValueError(f"chunk is not base64: {exc}") from None
    got = zlib.crc32(data)
    if got != crc32:
        raise ValueError(f"chunk CRC32 {got:#010x} does not match {crc32:#010x}")
    return data


@dataclass
class Upload:
    log_id: str
    chunks: list[Chunk]
    retry_s: float = 2.0
    window: int = 8  # chunks in flight before waiting for acks
    acked: set[int] = field(default_factory=set)
    sent_ns: dict[int, int] = field(default_factory=dict)
    resends: int = 0

    @property
    def done(self) -> bool:
        return len(self.acked) == len(self.chunks)

    def due(self, now_ns: int) -> list[Chunk]:
        """Chunks to send now: never sent, or unacknowledged for ``retry_s``."""
        out: list[Chunk] = []
        in_flight = sum(
            1
            for i, t in self.sent_ns.items()
            if i not in self.acked and now_ns - t < self.retry_s * 1e9
        )
        for c in self.chunks:
            if c.index in self.acked:
                continue
            last = self.sent_ns.get(c.index)
            if last is not None and now_ns - last < self.retry_s * 1e9:
                continue
            if in_flight >= self.window:
                break
            if last is not None:
                self.resends += 1
            self.sent_ns[c.index] = now_ns
            in_flight += 1
            out.append(c)
        return out

    def on_ack(self, chunk_index: int, ok: bool) -> None:
        if ok and 0 <= chunk_index < len(self.chunks):
            self.acked.add(chunk_index)
        elif not ok:
            self.sent_ns.pop(chunk_index, None)  # refused: send again at the next call
