"""The two set-up steps every program repeats: a bus on a Zenoh session, and the swarm clock.

Services get both from :func:`swarmdock.runtime.service.open_runtime`; tools (launcher, mission
client, demo, benchmarks) call these directly instead of building sessions and clocks by hand.
"""

from __future__ import annotations

from typing import Literal

from swarmdock.runtime.bus import Bus, open_session
from swarmdock.runtime.clock import BusClock, Clock, WallClock
from swarmdock.runtime.errors import ClockError
from swarmdock.runtime.settings import ZenohSettings
from swarmdock.schemas.keys import Keys


def connect(
    endpoint: str | None = None,
    *,
    zenoh: ZenohSettings | None = None,
    router: bool = False,
) -> Bus:
    """A bus on a new session: a client of ``endpoint``, a router listening on it
    (``router=True``), or whatever ``zenoh`` settings say."""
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
