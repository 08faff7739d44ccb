"""The two set-up steps every program repeats: a bus on a Zenoh session, and the swarm clock.

Services get both from :func:`swarmdock.runtime.service.open_runtime`; tools (launcher, mission
client, demo, benchmarks) call these directly instead of building sessions and clocks by hand.
"""

from __future__ import annotations

import threading
from typing import Literal

import zenoh as zenoh_

from swarmdock.runtime.bus import Bus, open_session
from swarmdock.runtime.clock import BusClock, Clock, WallClock
from swarmdock.runtime.errors import ClockError
from swarmdock.runtime.settings import ZenohSettings
from swarmdock.schemas.keys import Keys


class SharedSessions:
    """One Zenoh session for every service of a process that has the same Zenoh settings
    (composition, ``swarmdock host``): a message between them is handed over inside the
    session, not sent to the router and back (on this 2-core VM one such hop costs ~0.7 ms,
    in the session ~0.15). Services with their own identity (TLS) get a session each."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._by_settings: dict[str, zenoh_.Session] = {}

    def bus(self, settings: ZenohSettings) -> Bus:
        key = settings.model_dump_json()
        with self._lock:
            session = self._by_settings.get(key)
            if session is None or session.is_closed():
                session = self._by_settings[key] = open_session(settings)
        return Bus(session, owns_session=False)

    def __len__(self) -> int:
        return len(self._by_settings)

    def close(self) -> None:
        with self._lock:
            sessions, self._by_settings = list(self._by_settings.values()), {}
        for session in sessions:
            if not session.is_closed():
                session.close()  # type: ignore[no-untyped-call]


def connect(
    endpoint: str | None = None,
    *,
    zenoh: ZenohSettings | None = None,
    router: bool = False,
    shared: SharedSessions | None = None,
) -> Bus:
    """A bus on a new session: a client of ``endpoint``, a router listening on it
    (``router=True``), or whatever ``zenoh`` settings say; with ``shared``, on the process's
    session for those settings."""
    if shared is not None and zenoh is not None:
        return shared.bus(zenoh)
    if zenoh is None:
        if endpoint is None:
            raise ValueError("connect() needs an endpoint or zenoh settings")
        zenoh = (
            ZenohSettings(mode="router", listen=[endpoint])
            if router
            else ZenohSettings(mode="client", connect=[endpoint])
        )
    return Bus(open_session(zenoh))


def swarm_clock(
    bus: Bus,
    keys: Keys,
    kind: Literal["wall", "sim", "auto"],
    *,
    timeout_s: float = 10.0,
) -> Clock:
    """The clock every rate and timeout follows: wall time, or the simulator's ticks on
    ``<ns>/clock`` (waited for up to ``timeout_s``; "auto" falls back to wall time when none
    come, "sim" raises :class:`ClockError`)."""
    if kind == "wall":
        return WallClock()
    clock = BusClock()
    bus.subscribe_raw(keys.clock(), clock.on_payload)
    if clock.started.wait(timeout_s):
        return clock
    if kind == "auto":
        return WallClock()
    raise ClockError(f"no simulator clock on {keys.clock()!r} within {timeout_s} s")
