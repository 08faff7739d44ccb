"""What a broker must not forget across a restart, in SQLite on the vehicle (stdlib ``sqlite3``:
one file, atomic transactions, no server): the votes it gave (forgetting one could let it vote
twice), the claims it holds, every request it knows, and the data-log chunks it has stored.

A vote is written before the reply that grants it leaves (``synchronous=FULL``), so a crash
between the two can only lose a vote the candidate never saw.
"""

from __future__ import annotations

import sqlite3
import threading
from pathlib import Path
from typing import Any

from swarmdock.schemas.codec import decode, encode
from swarmdock.schemas.errors import DecodeError, SwarmdockError
from swarmdock.schemas.messages import DockingRequest, RequestEvent
from swarmdock.swarm.quorum import Lease, Vote

_SCHEMA = """
CREATE TABLE IF NOT EXISTS votes (request_id TEXT PRIMARY KEY, holder TEXT NOT NULL,
    epoch INTEGER NOT NULL, until_ns INTEGER NOT NULL);
CREATE TABLE IF NOT EXISTS held (request_id TEXT PRIMARY KEY, epoch INTEGER NOT NULL,
    dock_index INTEGER, sent_ns INTEGER NOT NULL, until_ns INTEGER NOT NULL);
CREATE TABLE IF NOT EXISTS requests (request_id TEXT PRIMARY KEY, event BLOB NOT NULL,
    request BLOB, created_ns INTEGER NOT NULL);
CREATE TABLE IF NOT EXISTS datalog (amussel_id TEXT NOT NULL, log_id TEXT NOT NULL,
    chunk_index INTEGER NOT NULL, chunk_count INTEGER NOT NULL, data BLOB NOT NULL,
    crc32 INTEGER NOT NULL, stored_ns INTEGER NOT NULL,
    PRIMARY KEY (amussel_id, log_id, chunk_index));
CREATE TABLE IF NOT EXISTS forwarded (amussel_id TEXT NOT NULL, log_id TEXT NOT NULL,
    to_id TEXT NOT NULL, done_ns INTEGER NOT NULL, PRIMARY KEY (amussel_id, log_id, to_id));
"""


class LedgerError(SwarmdockError, OSError):
    """The broker's state file cannot be opened or written; the message names the file."""


class Ledger:
    def __init__(self, path: Path | str) -> None:
        self.path = Path(path) if str(path) != ":memory:" else path
        self._lock = threading.Lock()  # the vote queryable and the main loop share it
        try:
            if isinstance(self.path, Path):
                self.path.parent.mkdir(parents=True, exist_ok=True)
            self._db = sqlite3.connect(str(path), check_same_thread=False, isolation_level=None)
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=FULL")
            self._db.executescript(_SCHEMA)
        except (OSError, sqlite3.Error) as exc:
            raise LedgerError(f"broker ledger {path}: {exc}") from None

    def _run(self, sql: str, args: tuple[object, ...] = ()) -> list[tuple[Any, ...]]:
        try:
            with self._lock:
                return self._db.execute(sql, args).fetchall()
        except sqlite3.Error as exc:
            raise LedgerError(f"broker ledger {self.path}: {exc}") from None

    # --- votes ------------------------------------------------------------------------------
    def vote(self, request_id: str) -> Vote | None:
        rows = self._run(
            "SELECT holder, epoch, until_ns FROM votes WHERE request_id = ?", (request_id,)
        )
        if not rows:
            return None
        holder, epoch, until_ns = rows[0]
        return Vote(str(holder), int(epoch), int(until_ns))

    def set_vote(self, request_id: str, vote: Vote | None) -> None:
        if vote is None:
            self._run("DELETE FROM votes WHERE request_id = ?", (request_id,))
        else:
            self._run(
                "INSERT INTO votes VALUES (?, ?, ?, ?) ON CONFLICT(request_id) DO UPDATE SET"
                " holder = excluded.holder, epoch = excluded.epoch, until_ns = excluded.until_ns",
                (request_id, vote.holder, vote.epoch, vote.until_ns),
            )

    # --- claims held ------------------------------------------------------------------------
    def held(self) -> list[Lease]:
        rows = self._run("SELECT request_id, epoch, dock_index, sent_ns, until_ns FROM held")
        return [
            Lease(str(r), int(e), None if d is None else int(d), int(s), int(u))
            for r, e, d, s, u in rows
        ]

    def set_held(self, lease: Lease) -> None:
        self._run(
            "INSERT INTO held VALUES (?, ?, ?, ?, ?) ON CONFLICT(request_id) DO UPDATE SET"
            " epoch = excluded.epoch, dock_index = excluded.dock_index,"
            " sent_ns = excluded.sent_ns, until_ns = excluded.until_ns",
            (lease.request_id, lease.epoch, lease.dock_index, lease.sent_ns, lease.until_ns),
        )

    def drop_held(self, request_id: str) -> None:
        self._run("DELETE FROM held WHERE request_id = ?", (request_id,))

    # --- requests ---------------------------------------------------------------------------
    def save_request(
        self, event: RequestEvent, request: DockingRequest | None, created_ns: int
    ) -> None:
        self._run(
            "INSERT INTO requests VALUES (?, ?, ?, ?) ON CONFLICT(request_id) DO UPDATE SET"
            " event = excluded.event, request = COALESCE(excluded.request, requests.request)",
            (
                event.request_id,
                encode(event),
                encode(request) if request is not None else None,
                created_ns,
            ),
        )

    def requests(self) -> list[tuple[RequestEvent, DockingRequest | None, int]]:
        out: list[tuple[RequestEvent, DockingRequest | None, int]] = []
        for ev, req, created in self._run("SELECT event, request, created_ns FROM requests"):
            try:
                out.append(
                    (
                        decode(RequestEvent, bytes(ev)),
                        decode(DockingRequest, bytes(req)) if req is not None else None,
                        int(created),
                    )
                )
            except DecodeError as exc:
                raise LedgerError(f"broker ledger {self.path}: bad request row: {exc}") from None
        return out

    # --- data logs --------------------------------------------------------------------------
    def store_chunk(
        self,
        amussel_id: str,
        log_id: str,
        chunk_index: int,
        chunk_count: int,
        data: bytes,
        crc32: int,
        now_ns: int,
    ) -> bool:
        """Store one chunk exactly once; False when it was already there (a resend)."""
        try:
            with self._lock:
                cur = self._db.execute(
                    "INSERT OR IGNORE INTO datalog VALUES (?, ?, ?, ?, ?, ?, ?)",
                    (amussel_id, log_id, chunk_index, chunk_count, data, crc32, now_ns),
                )
                return cur.rowcount == 1
        except sqlite3.Error as exc:
            raise LedgerError(f"broker ledger {self.path}: {exc}") from None

    def chunks(self, amussel_id: str, log_id: str) -> list[tuple[int, int, bytes]]:
        rows = self._run(
            "SELECT chunk_index, chunk_count, data FROM datalog WHERE amussel_id = ? AND log_id = ?"
            " ORDER BY chunk_index",
            (amussel_id, log_id),
        )
        return [(int(i), int(n), bytes(d)) for i, n, d in rows]

    def logs_to_forward(self, to_id: str) -> list[tuple[str, str]]:
        """(aMussel, log) of every complete stored log not yet acknowledged by ``to_id``."""
        rows = self._run(
            "SELECT d.amussel_id, d.log_id FROM datalog d"
            " LEFT JOIN forwarded f ON f.amussel_id = d.amussel_id AND f.log_id = d.log_id"
            " AND f.to_id = ? WHERE f.log_id IS NULL"
            " GROUP BY d.amussel_id, d.log_id HAVING COUNT(*) = MAX(d.chunk_count)"
            " ORDER BY MIN(d.stored_ns)",
            (to_id,),
        )
        return [(str(a), str(b)) for a, b in rows]

    def mark_forwarded(self, amussel_id: str, log_id: str, to_id: str, now_ns: int) -> None:
        self._run(
            "INSERT OR IGNORE INTO forwarded VALUES (?, ?, ?, ?)",
            (amussel_id, log_id, to_id, now_ns),
        )

    def datalog_counts(self) -> tuple[int, int]:
        """(chunks stored, bytes stored)"""
        rows = self._run("SELECT COUNT(*), COALESCE(SUM(LENGTH(data)), 0) FROM datalog")
        return int(rows[0][0]), int(rows[0][1])

    def close(self) -> None:
        with self._lock:
            self._db.close()
