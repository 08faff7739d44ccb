"""What the docking service must not forget across a restart, in SQLite on the vehicle (stdlib
``sqlite3``: one file, atomic writes, no server). One row: the machine's snapshot as JSON."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path
from typing import Any

from swarmdock.schemas.errors import SwarmdockError


class StoreError(SwarmdockError, OSError):
    """The state file cannot be opened or read; the message names the file."""


class StateStore:
    def __init__(self, path: Path) -> None:
        self.path = path
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._db = sqlite3.connect(path, check_same_thread=False, isolation_level=None)
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute(
                "CREATE TABLE IF NOT EXISTS state (key TEXT PRIMARY KEY, value TEXT NOT NULL,"
                " saved_ns INTEGER NOT NULL)"
            )
        except (OSError, sqlite3.Error) as exc:
            raise StoreError(f"docking state {path}: {exc}") from None
        self._last = ""

    def load(self) -> dict[str, Any] | None:
        try:
            row = self._db.execute("SELECT value FROM state WHERE key = 'machine'").fetchone()
        except sqlite3.Error as exc:
            raise StoreError(f"docking state {self.path}: {exc}") from None
        if row is None:
            return None
        try:
            doc = json.loads(row[0])
        except ValueError as exc:
            raise StoreError(f"docking state {self.path}: not JSON: {exc}") from None
        self._last = row[0]
        return doc if isinstance(doc, dict) else None

    def save(self, snapshot: dict[str, Any], now_ns: int) -> bool:
        """Write the snapshot if it changed; True when written."""
        text = json.dumps(snapshot, sort_keys=True)
        if text == self._last:
            return False
        self._db.execute(
            "INSERT INTO state (key, value, saved_ns) VALUES ('machine', ?, ?)"
            " ON CONFLICT(key) DO UPDATE SET value = excluded.value, saved_ns = excluded.saved_ns",
            (text, now_ns),
        )
        self._last = text
        return True

    def close(self) -> None:
        self._db.close()
