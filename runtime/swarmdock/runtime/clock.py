"""The swarm clock: every rate, timeout and watchdog in every service reads time from here.

* :class:`WallClock`: the vehicle's own clock (real time).
* :class:`BusClock`: follows the simulator's :class:`ClockTick` on ``<ns>/clock``; it stands
  still until the first tick and whenever the simulator pauses, so the whole system runs
  accelerated (or slowed) with the simulator.
* :class:`ManualClock`: set by its owner (the simulator itself, and tests).
"""

from __future__ import annotations

import threading
import time
from typing import TYPE_CHECKING, Protocol

from swarmdock.runtime.lockstep import IDLE_WAIT_S
from swarmdock.schemas.codec import decode
from swarmdock.schemas.errors import DecodeError
from swarmdock.schemas.messages import ClockTick

if TYPE_CHECKING:
    from swarmdock.runtime.bus import Waker
    from swarmdock.runtime.lockstep import Reporter


class Clock(Protocol):
    def now_ns(self) -> int: ...

    def sleep_until_ns(self, t_ns: int, stop: threading.Event) -> bool:
        """Wait until the clock reaches ``t_ns``; False when ``stop`` was set first."""
        ...

    @property
    def speed(self) -> float: ...


def now_s(clock: Clock) -> float:
    return clock.now_ns() * 1e-9


def sleep_s(clock: Clock, duration_s: float, stop: threading.Event) -> bool:
    return clock.sleep_until_ns(clock.now_ns() + int(duration_s * 1e9), stop)


class WallClock:
    speed = 1.0

    def now_ns(self) -> int:
        return time.time_ns()

    def sleep_until_ns(self, t_ns: int, stop: threading.Event) -> bool:
        while not stop.is_set():
            left_s = (t_ns - time.time_ns()) * 1e-9
            if left_s <= 0:
                return True
            stop.wait(min(left_s, 0.5))
        return False


class ManualClock:
    """A clock its owner advances; waiters wake when it passes their deadline."""

    def __init__(self, start_ns: int = 0, speed: float = 1.0) -> None:
        self._t_ns = start_ns
        self._speed = speed
        self._cond = threading.Condition()
        #: bumped when the clock is deliberately set back (a new epoch: the simulator restarted)
        self.epoch = 0
        #: lockstep simulation: told whenever a thread sleeps on this clock, and until when
        self.lockstep: Reporter | None = None
        #: lockstep: each sleeping thread's deadline (a tick short of every one wakes none)
        self._sleepers: dict[int, int] = {}

    @property
    def speed(self) -> float:
        return self._speed

    def now_ns(self) -> int:
        return self._t_ns

    def set_ns(self, t_ns: int, speed: float | None = None) -> None:
        with self._cond:
            moved = t_ns > self._t_ns
            self._t_ns = max(self._t_ns, t_ns)  # never backwards
            if speed is not None:
                self._speed = speed
            lockstep = self.lockstep
            if lockstep is None:
                self._cond.notify_all()
                return
            # lockstep: a sleeper whose deadline is still ahead would only wake to say it
            # waits at the new time (40 ticks a simulated second; the camera's deadline comes
            # every fourth). Its reporter says so for it (Reporter._state), and wakes none
            if not self._sleepers or min(self._sleepers.values()) <= self._t_ns:
                self._cond.notify_all()
            if moved:
                lockstep.ticked()

    def reset_ns(self, t_ns: int) -> None:
        """Set the clock back: a new epoch; every sleeper wakes (its deadline was in the old one)."""
        with self._cond:
            self._t_ns = t_ns
            self.epoch += 1
            self._cond.notify_all()

    def sleep_until_ns(self, t_ns: int, stop: threading.Event) -> bool:
        with self._cond:
            epoch = self.epoch
            while self._t_ns < t_ns and self.epoch == epoch:
                if stop.is_set():
                    return False
                if self.lockstep is None:
                    self._cond.wait(0.05)
                else:  # a tick at its deadline wakes it (see lockstep.IDLE_WAIT_S)
                    me = threading.get_ident()
                    self._sleepers[me] = t_ns
                    self.lockstep.wait_begins(t_ns)
                    self._cond.wait(IDLE_WAIT_S)
                    self._sleepers.pop(me, None)
                if self.lockstep is not None:
                    self.lockstep.wait_ends()
        return not stop.is_set()


#: the last tick decoded in this process, with its bytes: in a composed process every
#: service's clock receives each tick (eight decodes of the same bytes a step in a lockstep
#: trial); ticks are only read, never changed, so the clocks share one
_last_tick: tuple[bytes, ClockTick] | None = None


class BusClock(ManualClock):
    """Follows the simulator's ticks. Fed by a Zenoh subscriber callback (decoding a tiny JSON
    and notifying a condition; it never blocks)."""

    #: consecutive ticks of a new timeline before the clock follows a jump back (sim restarted)
    RESTART_TICKS = 10

    def __init__(self, *, max_jump_s: float = 5.0) -> None:
        super().__init__(0, 1.0)
        self.started = threading.Event()
        self.rejected = 0
        #: ticks refused as a jump forward (one forged tick far ahead must not freeze every
        #: timer of the service): a jump is believed only once the next tick continues from it
        self.refused_jumps = 0
        self.max_jump_ns = int(max_jump_s * 1e9)
        self._ahead: int | None = None
        self._behind: list[int] = []
        #: lockstep simulation: a tick also wakes the service's bus waits, in the same step
        self.waker: Waker | None = None
        #: the sender of the ticks (the simulator): what it puts belongs to the step it reaches
        #: a service in (see swarmdock.runtime.lockstep.step_of)
        self.owner: str | None = None

    def on_payload(self, payload: bytes) -> None:
        global _last_tick
        last = _last_tick  # one read: another clock's callback may replace it meanwhile
        if last is not None and last[0] == payload:
            tick = last[1]
        else:
            try:
                tick = decode(ClockTick, payload)
            except DecodeError:
                self.rejected += 1
                return
            _last_tick = (payload, tick)
        self.owner = tick.sender_id
        if self.waker is not None:
            waker = self.waker
            waker.notify_after(lambda: self.offer(tick.sim_time_ns, tick.speed))
        else:
            self.offer(tick.sim_time_ns, tick.speed)

    def offer(self, t_ns: int, speed: float) -> None:
        """One tick of the swarm clock (decoded)."""
        if not self.started.is_set():
            self.set_ns(t_ns, speed)
            self.started.set()
            return
        now = self.now_ns()
        if t_ns > now + self.max_jump_ns:  # far ahead: wait for the next tick to confirm it
            if self._ahead is not None and 0 <= t_ns - self._ahead <= self.max_jump_ns:
                self._ahead = None
                self.set_ns(t_ns, speed)
            else:
                self._ahead = t_ns
                self.refused_jumps += 1
            return
        self._ahead = None
        if t_ns < now - self.max_jump_ns:  # far behind: a restarted simulator, if it goes on
            run = self._behind
            if run and not 0 <= t_ns - run[-1] <= self.max_jump_ns:
                run.clear()
            run.append(t_ns)
            if len(run) >= self.RESTART_TICKS:
                run.clear()
                self.reset_ns(t_ns)
            return
        self._behind.clear()
        self.set_ns(t_ns, speed)
