"""The service runtime: what every swarmdock service stands on.

A service is ``main(settings, rt)``: typed settings in, a :class:`Runtime` injected. The runtime
owns the Zenoh session (through :class:`Bus`), the clock, logging, the liveliness token
``<ns>/@alive/<vehicle>/<service>``, the status queryable, the heartbeat, and clean shutdown on
SIGINT / SIGTERM (every declaration undeclared, the session closed).
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import zenoh

from swarmdock.runtime import settings as settings_mod
from swarmdock.runtime.bus import Bus
from swarmdock.runtime.clock import BusClock, Clock, WallClock
from swarmdock.runtime.connect import SharedSessions, connect
from swarmdock.runtime.errors import ClockError, RuntimeError_
from swarmdock.runtime.lockstep import Counts, Reporter, local_barrier
from swarmdock.runtime.log import kv, setup
from swarmdock.runtime.settings import ServiceSettings
from swarmdock.schemas.errors import SwarmdockError
from swarmdock.schemas.keys import Keys
from swarmdock.schemas.messages import Heartbeat, ServiceState, ServiceStatus


class Runtime:
    """Everything a running service needs, already connected."""

    def __init__(
        self,
        name: str,
        settings: ServiceSettings,
        bus: Bus,
        clock: Clock,
        log: logging.Logger,
        stop: threading.Event | None = None,
    ) -> None:
        self.name = name
        self.settings = settings
        self.bus = bus
        self.clock = clock
        self.log = log
        self.keys = Keys(settings.namespace, settings.vehicle_id)
        self.sender_id = f"{settings.vehicle_id}/{name}"
        self.stop = stop or threading.Event()
        self.state = ServiceState.STARTING
        #: free-form figures a service reports in its status (counts, rates, its phase)
        self.detail: dict[str, Any] = {}
        self._started_monotonic = time.monotonic()
        self._hb_seq = 0

    def now_ns(self) -> int:
        return self.clock.now_ns()

    def stamp(self, capture_ns: int | None = None) -> dict[str, Any]:
        """The common message fields: ``Model(**rt.stamp(capture_ns), ...)``."""
        now = self.clock.now_ns()
        return {
            "sender_id": self.sender_id,
            "capture_ns": now if capture_ns is None else capture_ns,
            "publish_ns": now,
        }

    def ticks(self, rate_hz: float) -> Iterator[int]:
        """Yield the clock time once per period until the service stops; a loop that falls
        more than a period behind skips ahead instead of bursting to catch up."""
        period_ns = int(1e9 / rate_hz)
        next_ns = self.clock.now_ns()
        while not self.stop.is_set():
            if not self.clock.sleep_until_ns(next_ns, self.stop):
                return
            now = self.clock.now_ns()
            yield now
            next_ns += period_ns
            if now > next_ns + period_ns or now < next_ns - 2 * period_ns:
                next_ns = now  # fell behind, or the clock started a new epoch

    def status(self) -> ServiceStatus:
        return ServiceStatus(
            **self.stamp(),
            service=self.name,
            vehicle_id=self.settings.vehicle_id,
            state=self.state,
            uptime_s=time.monotonic() - self._started_monotonic,
            pid=os.getpid(),
            received=dict(self.bus.counters.received),
            rejected=dict(self.bus.counters.rejected),
            last_error=self.bus.counters.last_error,
            detail=self.detail,
            declared=list(self.bus.declarations),
        )

    def _heartbeat_loop(self, period_s: float) -> None:
        pub = self.bus.publisher(self.keys.heartbeat(self.name), latest_only=True)
        while not self.stop.wait(period_s):  # wall time: liveness of the process itself
            self._hb_seq += 1
            pub.put(
                Heartbeat(**self.stamp(), service=self.name, seq=self._hb_seq, state=self.state)
            )


@contextmanager
def open_runtime(
    name: str,
    settings: ServiceSettings,
    *,
    log: logging.Logger | None = None,
    clock_timeout_s: float = 30.0,
    stop: threading.Event | None = None,
    sessions: SharedSessions | None = None,
) -> Iterator[Runtime]:
    """Connect a service (session, clock, liveliness, status, heartbeat); undo it all on exit.
    ``sessions``: the process's shared sessions (composition), else a session of its own."""
    log = log or logging.getLogger(f"swarmdock.{name}")
    keys = Keys(settings.namespace, settings.vehicle_id)
    # before the session: the threads Zenoh starts for it inherit the affinity
    if settings.cpus:
        set_thread_cpus(settings.cpus, log)
    bus = connect(zenoh=settings.zenoh, shared=sessions)
    # after the session (whose runtime threads serve every service of a composed process),
    # before this service's own threads (which inherit it)
    if settings.nice:
        set_thread_nice(settings.nice, log)
    # what the kernel gives this service's thread (the status reports it)
    nice = _thread_nice()
    if settings.sim_lockstep:  # counted (and delivered in order) from the first declaration
        bus.counts = Counts()
    try:
        clock: Clock
        if settings.clock == "sim":  # waited for below, once the status queryable is up
            bus_clock = BusClock(max_jump_s=settings.clock_max_jump_s)
            bus.subscribe_raw(keys.clock(), bus_clock.on_payload)
            clock = bus_clock
        else:
            clock = WallClock()
        bus.clock = clock
        rt = Runtime(name, settings, bus, clock, log, stop)
        # which Zenoh session carries this service (shared by a composed process's services)
        rt.detail.update(zid=str(bus.session.zid()), nice=nice, cpus=_thread_cpus())
        reporter = _lockstep(rt) if settings.sim_lockstep else None
        bus.serve(keys.service_status(name), lambda _payload: rt.status())
        if isinstance(clock, BusClock) and not _wait_either(
            clock.started, rt.stop, clock_timeout_s
        ):
            raise ClockError(f"no simulator clock on {keys.clock()!r} within {clock_timeout_s} s")
        bus.declare_alive(keys.alive(name))
        hb = threading.Thread(
            target=rt._heartbeat_loop,
            args=(settings.heartbeat_period_s,),
            name="heartbeat",
            daemon=True,
        )
        hb.start()
        rt.state = ServiceState.RUNNING
        log.info(
            "service up",
            extra=kv(
                vehicle=settings.vehicle_id,
                mode=settings.zenoh.mode,
                clock=settings.clock,
                zid=str(bus.session.zid()),
            ),
        )
        try:
            yield rt
        finally:
            rt.state = ServiceState.STOPPING
            rt.stop.set()
            hb.join(timeout=2.0)
            if reporter is not None:
                reporter.close()
    finally:
        bus.close()
        log.info("service down")


def set_thread_nice(nice: int, log: logging.Logger) -> bool:
    """Give the calling thread (and the threads it starts) the niceness ``nice`` (Linux: a
    thread's id is a scheduling entity of its own). Raising it needs no privilege; a refusal
    (lowering it, another OS) is logged and the service runs on as started."""
    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), nice)
    except (OSError, AttributeError) as exc:
        log.warning(f"nice={nice} not applied: {exc}")
        return False
    log.info("niceness set", extra=kv(nice=nice))
    return True


def set_thread_cpus(cpus: Sequence[int], log: logging.Logger) -> bool:
    """Run the calling thread (and the threads it starts) on ``cpus`` only (Linux affinity, a
    thread's own); a CPU this host lacks, or another OS, is logged and the thread runs on as
    started."""
    try:
        os.sched_setaffinity(threading.get_native_id(), set(cpus))
    except (OSError, AttributeError, ValueError) as exc:
        log.warning(f"cpus={list(cpus)} not applied: {exc}")
        return False
    log.info("cpu affinity set", extra=kv(cpus=list(cpus)))
    return True


def _thread_cpus() -> list[int] | None:
    try:
        return sorted(os.sched_getaffinity(threading.get_native_id()))
    except (OSError, AttributeError):
        return None


def _thread_nice() -> int | None:
    try:
        return os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
    except (OSError, AttributeError):
        return None


def _lockstep(rt: Runtime) -> Reporter | None:
    """Lockstep simulation: count what the bus puts and receives, and report when the service
    has done its work for each step (see :mod:`swarmdock.runtime.lockstep`). The simulator
    itself, on wall time, only counts (its barrier reads the reports)."""
    bus, clock = rt.bus, rt.clock
    if not isinstance(clock, BusClock) or bus.counts is None:
        return None
    key = rt.keys.sim_lockstep(rt.name)
    pub = bus.publisher(key, latest_only=False, counted=False)
    session = bus.session
    reporter = Reporter(
        rt.name,
        clock.now_ns,
        bus.counts,
        pub.put,
        rt.stamp,
        bus.held,
        local=lambda: local_barrier(session, key),
    )
    bus.lockstep = clock.lockstep = reporter
    clock.waker = bus.waker
    reporter.start()
    rt.detail["lockstep"] = True
    return reporter


def _wait_either(ev: threading.Event, stop: threading.Event, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while not ev.is_set() and not stop.is_set() and time.monotonic() < deadline:
        ev.wait(0.1)
    return ev.is_set() or stop.is_set()


ServiceMain = Callable[[Any, Runtime], None]


def run_service(name: str, settings: ServiceSettings, main: ServiceMain) -> int:
    """Run ``main`` until it returns or SIGINT / SIGTERM arrives; return the exit status."""
    log = setup(name, level=settings.log_level, as_json=settings.log_json)
    log.info(
        "settings",
        extra=kv(
            **{k: v for k, v in settings.model_dump(mode="json").items() if k != "zenoh"},
            zenoh=settings.zenoh.model_dump(),
        ),
    )
    stop = threading.Event()  # exists before anything starts: no signal is ever missed

    def on_signal(signum: int, _frame: object) -> None:
        log.info("signal received, stopping", extra=kv(signal=signal.Signals(signum).name))
        stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:
        with open_runtime(name, settings, log=log, stop=stop) as rt:
            if not stop.is_set():
                main(settings, rt)
        return 0
    except SwarmdockError as exc:  # refused settings, a device, a store: said plainly
        log.error(str(exc))
        return 2
    except zenoh.ZError as exc:
        log.error(f"zenoh: {exc}")
        return 2
    except Exception:  # the one top-level catch: log it whole and exit non-zero
        log.exception("service failed")
        return 1


@dataclass(frozen=True)
class ServiceSpec:
    """One service program: its name, settings model, ``main`` and command line. Each service
    module defines one (``SPEC``); ``swarmdock <service>`` runs it alone, ``swarmdock host`` runs
    several in one process (composition), each unchanged and on its own bus session."""

    name: str
    model: type[ServiceSettings]
    main: ServiceMain
    description: str
    add_flags: Callable[[argparse.ArgumentParser], None] | None = None
    apply_flags: Callable[[argparse.Namespace], dict[str, Any]] | None = None

    def settings(self, argv: list[str] | None) -> ServiceSettings | int:
        """The settings from a command line, or an exit status (printed what was wrong, or
        printed the settings for ``--print-settings``)."""
        parser = argparse.ArgumentParser(
            prog=f"swarmdock {self.name}", description=self.description
        )
        settings_mod.add_common_flags(parser)
        if self.add_flags:
            self.add_flags(parser)
        parser.add_argument(
            "--print-settings",
            action="store_true",
            help="print the effective settings as JSON and exit",
        )
        args = parser.parse_args(argv)
        overrides = settings_mod.overrides_from_args(args)
        if self.apply_flags:
            overrides = settings_mod._deep_merge(overrides, self.apply_flags(args))
        try:
            settings = settings_mod.load(
                self.model, file=args.config, overrides=overrides, service=self.name
            )
        except RuntimeError_ as exc:
            print(f"swarmdock {self.name}: {exc}", file=sys.stderr)
            return 2
        if args.print_settings:
            print(settings.model_dump_json(indent=2))
            return 0
        return settings

    def entry(self, argv: list[str] | None = None) -> int:
        settings = self.settings(argv)
        if isinstance(settings, int):
            return settings
        return run_service(self.name, settings, self.main)


def run_services(
    units: list[tuple[ServiceSpec, ServiceSettings]], *, share_sessions: bool = True
) -> int:
    """Several services in one process, each in its own thread with its own runtime
    (liveliness, status, declarations), sharing one stop: SIGINT / SIGTERM stops all, and one
    that fails stops the others (the process exits non-zero, so a supervisor restarts the unit
    whole). ``share_sessions``: services with the same Zenoh settings share one session (see
    :class:`~swarmdock.runtime.connect.SharedSessions`), else each opens its own."""
    sessions = SharedSessions() if share_sessions else None
    names = "+".join(dict.fromkeys(spec.name for spec, _ in units))
    first = units[0][1]
    setup(names, level=first.log_level, as_json=first.log_json, by_logger=True)
    log = logging.getLogger(f"swarmdock.{names}")
    stop = threading.Event()
    status: dict[str, int] = {}

    def on_signal(signum: int, _frame: object) -> None:
        log.info("signal received, stopping", extra=kv(signal=signal.Signals(signum).name))
        stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)

    def run_one(spec: ServiceSpec, settings: ServiceSettings) -> None:
        slog = logging.getLogger(f"swarmdock.{spec.name}")
        unit = f"{settings.vehicle_id}/{spec.name}"
        try:
            with open_runtime(spec.name, settings, log=slog, stop=stop, sessions=sessions) as rt:
                if not stop.is_set():
                    spec.main(settings, rt)
            status[unit] = 0
        except SwarmdockError as exc:
            slog.error(str(exc))
            status[unit] = 2
        except Exception:  # one top-level catch per hosted service
            slog.exception("service failed")
            status[unit] = 1
        finally:
            if status.get(unit, 1) != 0:
                stop.set()  # one down: the unit goes down whole

    threads = [
        threading.Thread(
            target=run_one, args=unit, name=f"{unit[1].vehicle_id}/{unit[0].name}", daemon=True
        )
        for unit in units
    ]
    for t in threads:
        t.start()
    while any(t.is_alive() for t in threads):
        for t in threads:
            t.join(timeout=0.2)
    if sessions is not None:
        sessions.close()
    return max(status.values(), default=1)
