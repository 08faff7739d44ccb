"""Lockstep simulation: the world advances only once every service in the loop has done its work
for the current step and no message between them is still on its way, so a seeded full-stack
run is bit-reproducible and runs as fast as the machine allows.

Each side's part:

* every bus counts what it puts and what reaches each of its subscriptions (:class:`Counts`);
* a service's :class:`Reporter` knows when every thread of it waits (on the clock or on the bus)
  and then says so on ``<ns>/sim/<vehicle>/lockstep/<service>`` with its counts and its next
  timer (:class:`~swarmdock.schemas.messages.LockstepReport`);
* in a service, a message put during a step is held until the next step (its inbox tags it
  with the step it was put in, :func:`step_of`), so what a service sees never depends on which
  thread ran first;
* the simulator's barrier (:func:`barrier_waits_for`) compares the reports: every service at the
  step's time (or asleep on its clock past it: :func:`at_step`), and for every key each
  subscriber has received all that was put on it; a service on the barrier's own session is
  not said on the bus: the barrier reads its report (:meth:`Reporter.pull`).

The services themselves are unchanged: the runtime hooks the clock's sleep and the bus's wait.
"""

from __future__ import annotations

import collections
import re
import threading
from collections.abc import Callable, Mapping
from typing import Any, NamedTuple, Protocol

import zenoh
from pydantic import BaseModel, ConfigDict, ValidationError

from swarmdock.schemas.messages import LockstepReport

#: the longest a thread of a service in the loop waits on the wall clock before it looks again.
#: In lockstep nothing it waits for moves without a tick or a message, and both wake it, so a
#: service's own short timeout (docking's 10 ms: ~100 wake-ups a second) only woke it, and its
#: reporter, for nothing: with 8 trials at once on 2 cores a trial's ~600 steps take ~45 s of
#: wall time, ~75 ms a step. It bounds how soon a thread sees its service stop.
IDLE_WAIT_S = 0.1


class _Stamp(BaseModel):
    """The two fields of any message's stamp a lockstep inbox reads at arrival."""

    model_config = ConfigDict(extra="ignore")
    sender_id: str = ""
    publish_ns: int = 0


#: how :func:`~swarmdock.schemas.codec.encode` begins every message: the stamp's fields first,
#: in the model's order (read here without parsing the rest: a world state is ~2 kB of JSON)
_HEAD = re.compile(
    rb'\{"schema_version":1,"sender_id":"([A-Za-z0-9_.:/-]*)","capture_ns":\d+,'
    rb'"publish_ns":(\d+)[,}]'
)


def _stamp_of(raw: bytes) -> tuple[str, int] | None:
    """The sender and publish time of a message as our encoder writes it (None: anything else,
    which then takes the full parse)."""
    head = _HEAD.match(raw)
    if head is None:
        return None
    return head.group(1).decode(), int(head.group(2))


def step_of(raw: bytes, now_ns: int, owner: str | None, ahead_ns: int) -> tuple[int, str]:
    """The step a message was put in, and its sender, from its JSON stamp (``raw``) and the
    receiving service's clock (``now_ns``).

    The world's clock tick reaches the services one by one: a service already at the new step
    can put a message that reaches another still at the old one. Tagged by the receiver's clock,
    that message would be taken in the new step if it outran the tick and in the step after if
    not; tagged by its sender's clock (its ``publish_ns``), it is always the step after. What
    the clock's ``owner`` (the simulator) puts between steps is stamped with the world's time
    ahead of the clock and belongs to the step it reached the service in, as does a stamp that
    is no step of this run (a client on wall time, or none)."""
    fast = _stamp_of(raw)
    if fast is not None:
        sender_id, publish_ns = fast
    else:
        try:
            stamp = _Stamp.model_validate_json(raw)
        except ValidationError:
            return now_ns, ""  # rejected, named, when taken
        sender_id, publish_ns = stamp.sender_id, stamp.publish_ns
    if sender_id != owner and now_ns < publish_ns <= now_ns + ahead_ns:
        return publish_ns, sender_id
    return now_ns, sender_id


class Counts:
    """What one bus has put and what has reached its subscriptions, cumulative per concrete
    key (the barrier compares them across services)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.sent: collections.Counter[str] = collections.Counter()
        self.arrived: dict[str, collections.Counter[str]] = {}
        #: called after each arrival (the reporter's wake-up)
        self.on_change: Callable[[], None] | None = None
        #: the last snapshot, while nothing was counted since (a service reports several
        #: times between two of its puts or arrivals: the same dicts, not copied again; they
        #: are only read)
        self._snapshot: tuple[dict[str, int], dict[str, dict[str, int]]] | None = None

    def put(self, key: str) -> None:
        with self._lock:
            self.sent[key] += 1
            self._snapshot = None

    def subscribed(self, subscription: str) -> None:
        """A subscription of this bus (reported from the start, before anything reaches it)."""
        with self._lock:
            self.arrived.setdefault(subscription, collections.Counter())
            self._snapshot = None

    def arrival(self, subscription: str, key: str) -> None:
        with self._lock:
            self.arrived.setdefault(subscription, collections.Counter())[key] += 1
            self._snapshot = None
        if self.on_change is not None:
            self.on_change()

    def snapshot(self) -> tuple[dict[str, int], dict[str, dict[str, int]]]:
        with self._lock:
            if self._snapshot is None:
                self._snapshot = dict(self.sent), {s: dict(c) for s, c in self.arrived.items()}
            return self._snapshot


#: what a report says: clock time, next timer, messages held, counts sent and arrived, asleep
_State = tuple[int, int | None, int, dict[str, int], dict[str, dict[str, int]], bool]


class Reporter:
    """One service's side: reports when every one of its threads waits at the current clock
    time (a thread counts once it first waits; a service's threads all wait on its clock or its
    bus)."""

    #: how often an unchanged report is said again (a report lost to a restarted simulator)
    REPEAT_S = 1.0

    def __init__(
        self,
        service: str,
        now_ns: Callable[[], int],
        counts: Counts,
        publish: Callable[[LockstepReport], None],
        stamp: Callable[[], dict[str, Any]],
        held: Callable[[], int],
        local: Callable[[], Callable[[Reporter], None] | None] | None = None,
    ) -> None:
        self.service = service
        self._now_ns = now_ns
        self._counts = counts
        self._publish = publish  # on the bus, when no barrier of this process takes it
        #: what a change of this service is told to in this process now (a barrier on the same
        #: session, which then reads the report itself: :meth:`pull`), if anything
        self._local = local
        self._stamp = stamp
        self._held = held
        self._cond = threading.Condition()
        self._last: _State | None = None  # the last report said
        self._threads: set[int] = set()
        #: thread -> (clock time it began waiting at, its deadline or None: any message)
        self._waiting: dict[int, tuple[int, int | None]] = {}
        self._dirty = False
        self._closed = False
        self.reports = 0
        counts.on_change = self.poke
        self._thread = threading.Thread(target=self._run, name="lockstep", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        self._thread.join(timeout=2.0)

    # --- the hooks (called with the clock's or the waker's lock held: the clock cannot move
    # between reading it here and the wait that follows) ---------------------------------------
    def wait_begins(self, deadline_ns: int | None) -> None:
        me = threading.get_ident()
        with self._cond:
            self._threads.add(me)
            self._waiting[me] = (self._now_ns(), deadline_ns)
            self._dirty = True
            if not self._hand_over():
                self._cond.notify_all()

    def wait_ends(self) -> None:
        with self._cond:
            self._waiting.pop(threading.get_ident(), None)

    def ticked(self) -> None:
        """The clock moved. A service whose last report says it sleeps on the clock until later
        does nothing before then: that report holds for this step (:func:`at_step`), and none
        is said (camera, motion and charger sleep through ~3 steps in 4 of a trial)."""
        with self._cond:
            last, now = self._last, self._now_ns()
            if (
                last is not None
                and last[5]
                and self._waiting
                and len(self._waiting) >= len(self._threads)
                and all(d is not None and d > now for _, d in self._waiting.values())
                and min(d for _, d in self._waiting.values() if d is not None) == last[1]
            ):
                return
        self.poke()

    def poke(self) -> None:
        """Something reached the service: its counts changed. Said only while every thread of
        the service waits (a busy service reports once it waits: ``wait_begins`` says it then;
        most arrivals find the service busy)."""
        with self._cond:
            self._dirty = True
            all_wait = bool(self._threads) and len(self._waiting) >= len(self._threads)
            if all_wait and not self._hand_over():
                self._cond.notify_all()

    def _hand_over(self) -> bool:
        """With ``_cond`` held: when a barrier of this process takes the reports, tell it that
        this service changed, in the thread that changed it (no wake-up of the reporting
        thread: in a composed lockstep trial that thread was ~9 % of the CPU); the barrier
        reads the report on its next pass (:meth:`pull`), so a burst of changes (a step's
        tick and its readings reach a service one after another) builds one report, not one
        each. False: there is none, the reporting thread says it on the bus (a put must not
        run under the waits' locks).

        Lock order: a service's waker or clock, then this, then the counts, the inboxes and
        the barrier's waker, which take no other lock (the barrier's pull takes this, then
        the counts and the inboxes, holding none)."""
        changed = self._local() if self._local is not None else None
        if changed is None:
            return False
        self._dirty = False
        changed(self)
        return True

    def pull(self, *, fresh: bool = False) -> StepReport | None:
        """A barrier of this process reads the report: None while a thread of the service is
        busy, or when it says nothing new (``fresh``: the barrier has none of this service yet,
        a simulator started again in the process, so the last one is said again)."""
        with self._cond:
            state = self._state()
            if state is None or (state == self._last and not fresh):
                return None
            self.reports += 1
            self._last = state
            return StepReport(self.service, *state)

    # --- the reporting thread ------------------------------------------------------------------
    def _state(self) -> _State | None:
        """What the report would say now, or None while a thread of the service is busy."""
        with self._cond:
            now = self._now_ns()
            if not self._threads or len(self._waiting) < len(self._threads):
                return None
            if any(t0 != now and (d is None or d <= now) for t0, d in self._waiting.values()):
                # a thread has not yet seen this step (one asleep on the clock until later has:
                # nothing wakes it before its deadline, and the clock does not wake it)
                return None
            deadlines = [d for _, d in self._waiting.values() if d is not None]
            on_messages = any(d is None for _, d in self._waiting.values())
        sent, arrived = self._counts.snapshot()
        next_ns = min(deadlines) if deadlines else None
        asleep = next_ns is not None and not on_messages
        return now, next_ns, self._held() if on_messages else 0, sent, arrived, asleep

    def _report(self, state: _State) -> LockstepReport:
        now, next_ns, pending, sent, arrived, asleep = state
        # built from this service's own counts (valid by construction): not validated again
        # (the simulator validates what it receives)
        return LockstepReport.model_construct(
            **self._stamp(),
            service=self.service,
            sim_time_ns=now,
            next_ns=next_ns,
            pending=pending,
            asleep=asleep,
            sent=sent,
            arrived=arrived,
        )

    def _run(self) -> None:
        while True:
            with self._cond:
                if not self._dirty and not self._closed:
                    self._cond.wait(self.REPEAT_S)
                if self._closed:
                    return
                again, self._dirty = not self._dirty, False
                if self._hand_over():  # the barrier reads it (a repeat: nothing new to read)
                    continue
            state = self._state()
            if state is None:
                continue
            # the report is built only when it is said (most wake-ups change nothing)
            if state != self._last or again:
                self._publish(self._report(state))
                self.reports += 1
                self._last = state


#: what a barrier of this process is told when a reporter on its session has changed
Changed = Callable[[Reporter], None]


class LocalBarriers:
    """Barriers that listen on a Zenoh session of this process, so that a reporter on the same
    session is read by the barrier itself instead of saying its reports on the bus: a
    composed lockstep trial (the simulator and every service on one session) changes ~8 400
    times, and a report on the bus costs a JSON encode, a put, a callback and a validated
    decode. What it reads says what the bus's report would (:class:`StepReport`); a reporter
    on another session (another process, another host) still says its reports on the bus,
    and the barrier takes both."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        #: id of the session -> (the barrier's key expression, what is told of a change)
        self._by_session: dict[int, list[tuple[str, Changed]]] = {}
        #: (session id, key) -> (the version it was looked up at, its answer): every change
        #: of every reporter asks, and the answer changes only with serve / undo
        self._found: dict[tuple[int, str], tuple[int, Changed | None]] = {}
        self._version = 0

    def serve(self, session: object, key_expr: str, changed: Changed) -> Callable[[], None]:
        """Be told of changes of reporters on ``session`` for keys in ``key_expr``; returns
        the undo."""
        entry = (key_expr, changed)
        with self._lock:
            self._by_session.setdefault(id(session), []).append(entry)
            self._version += 1
            self._found.clear()

        def undo() -> None:
            with self._lock:
                served = self._by_session.get(id(session), [])
                if entry in served:
                    served.remove(entry)
                if not served:
                    self._by_session.pop(id(session), None)
                self._version += 1
                self._found.clear()

        return undo

    def for_key(self, session: object, key: str) -> Changed | None:
        """What is told of a change of a reporter on ``session`` at ``key`` in this process,
        if anything."""
        hit = self._found.get((id(session), key))
        if hit is not None and hit[0] == self._version:
            return hit[1]
        with self._lock:
            served = self._by_session.get(id(session)) or []
            found = next((d for expr, d in served if _matches(expr, key)), None)
            self._found[(id(session), key)] = (self._version, found)
            return found


#: this process's barriers (the simulator's, when it shares its session with the services)
LOCAL_BARRIERS = LocalBarriers()


def local_barrier(session: object, key: str) -> Changed | None:
    """What is told of a change of a reporter on ``session`` at ``key`` in this process now,
    if anything."""
    return LOCAL_BARRIERS.for_key(session, key)


_MATCH: dict[tuple[str, str], bool] = {}


def _matches(subscription: str, key: str) -> bool:
    got = _MATCH.get((subscription, key))
    if got is None:
        got = _MATCH[(subscription, key)] = zenoh.KeyExpr(subscription).intersects(
            zenoh.KeyExpr(key)
        )
    return got


#: the keys put so far (in the order first put) -> per subscription, the ones it takes: the
#: barrier asks on every pass, and after the first steps the keys no longer change, so each
#: pass looks a subscription up once instead of testing it against every key
_ROUTES: dict[tuple[str, ...], dict[str, tuple[str, ...]]] = {}


def _keys_taken(keys: tuple[str, ...], subscription: str) -> tuple[str, ...]:
    table = _ROUTES.get(keys)
    if table is None:
        if len(_ROUTES) > 256:  # keys that keep changing (a test's many runs): stay small
            _ROUTES.clear()
        table = _ROUTES[keys] = {}
    taken = table.get(subscription)
    if taken is None:
        taken = table[subscription] = tuple(k for k in keys if _matches(subscription, k))
    return taken


Route = tuple[str, str, str]  # (service, its subscription, a concrete key)


class Counted(Protocol):
    """What the barrier reads of one side: a service's report, or the simulator's own counts."""

    @property
    def service(self) -> str: ...
    @property
    def sent(self) -> Mapping[str, int]: ...
    @property
    def arrived(self) -> Mapping[str, Mapping[str, int]]: ...


class Reported(Counted, Protocol):
    """What the barrier reads of a service's report: a
    :class:`~swarmdock.schemas.messages.LockstepReport` off the bus, or a :class:`StepReport`
    read in the process."""

    @property
    def sim_time_ns(self) -> int: ...
    @property
    def next_ns(self) -> int | None: ...
    @property
    def pending(self) -> int: ...
    @property
    def asleep(self) -> bool: ...


class StepReport(NamedTuple):
    """A report as a barrier of the same process reads it (:meth:`Reporter.pull`): what a
    :class:`~swarmdock.schemas.messages.LockstepReport` says, without building the message
    (~5 000 a trial; a message cost ~10 us each)."""

    service: str
    sim_time_ns: int
    next_ns: int | None
    pending: int
    sent: dict[str, int]
    arrived: dict[str, dict[str, int]]
    asleep: bool


class OwnCounts(NamedTuple):
    """The simulator's own side, read on every pass of the barrier (no report to build)."""

    service: str
    sent: dict[str, int]
    arrived: dict[str, dict[str, int]]


def missing_messages(
    reports: Mapping[str, Reported], expected: set[str], own: Counted
) -> dict[Route, int]:
    """Per route, how many messages put on the key (by an expected service or the simulator,
    ``own``) have not reached that subscription."""
    sides: list[Counted] = [own, *(reports[s] for s in sorted(expected) if s in reports)]
    sent: collections.Counter[str] = collections.Counter()
    for r in sides:
        sent.update(r.sent)
    keys = tuple(sent)
    out: dict[Route, int] = {}
    for r in sides:
        for subscription, got in r.arrived.items():
            for key in _keys_taken(keys, subscription):
                # a key may also carry messages from outside the loop (a mission client)
                n = sent[key]
                if got.get(key, 0) < n:
                    out[(r.service, subscription, key)] = n - got.get(key, 0)
    return out


def at_step(report: Reported, t_ns: int) -> bool:
    """Whether a service's report says it has done its work for step ``t_ns``: it reported at
    that time, or it sleeps on the clock past it (asleep since an earlier step, nothing of it
    moves before its deadline; what reaches it meanwhile changes its counts, and those are
    reported)."""
    if report.sim_time_ns == t_ns:
        return True
    return (
        report.asleep and report.next_ns is not None and report.sim_time_ns < t_ns < report.next_ns
    )


def barrier_waits_for(
    t_ns: int,
    reports: Mapping[str, Reported],
    expected: set[str],
    own: Counted,
    before_start: Mapping[Route, int] | None = None,
) -> str:
    """What the barrier for step ``t_ns`` still waits for ('' when nothing): a report of each
    expected service at that time, and every message put on a key (by any of them or by the
    simulator, ``own``) arrived at every subscription of theirs that takes the key, but for
    ``before_start``: those put before their subscriber was up, which never arrive."""
    for service in sorted(expected):
        r = reports.get(service)
        if r is None:
            return f"{service}: no report yet"
        if not at_step(r, t_ns):
            return f"{service}: at {r.sim_time_ns * 1e-9:.3f} s"
    lost = before_start or {}
    for route, n in missing_messages(reports, expected, own).items():
        if n > lost.get(route, 0):
            return f"{route[0]}: {n} message(s) on {route[2]} still on their way"
    return ""


def next_step_ns(t_ns: int, reports: Mapping[str, Reported], max_step_ns: int) -> int:
    """When the world next has to wait: the earliest timer of any service, the next physics
    step when a service holds messages for it, and at most ``max_step_ns`` ahead."""
    out = t_ns + max_step_ns
    for r in reports.values():
        if r.pending:
            return t_ns + 1
        if r.next_ns is not None and r.next_ns > t_ns:
            out = min(out, r.next_ns)
    return out
