"""Lockstep simulation: the barrier's rule, a real service's reports over real Zenoh (what it
sees of a step, what it says), and the docking benchmark run twice giving one JSON."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
from typing import Any

import pytest

from swarmdock.runtime.bus import Bus
from swarmdock.runtime.clock import ManualClock
from swarmdock.runtime.connect import SharedSessions
from swarmdock.runtime.lockstep import (
    Counts,
    OwnCounts,
    Reporter,
    _Stamp,
    _stamp_of,
    barrier_waits_for,
    missing_messages,
    next_step_ns,
    step_of,
)
from swarmdock.runtime.service import Runtime
from swarmdock.runtime.settings import ServiceSettings
from swarmdock.schemas import messages as m
from swarmdock.schemas.codec import encode
from swarmdock.schemas.keys import Keys

from .conftest import client_settings, heavy, wait_for

MS = 1_000_000
STAMP: dict[str, Any] = {"sender_id": "apad1/test", "capture_ns": 0, "publish_ns": 0}


def report(service: str, t_ns: int, **kw: Any) -> m.LockstepReport:
    return m.LockstepReport(**STAMP, service=service, sim_time_ns=t_ns, **kw)


def test_barrier_waits_for_every_report_and_every_message() -> None:
    own = report("sim", 0, sent={"ns/sim/a/world": 2})
    cam = report("camera", 100 * MS, sent={"ns/a/frame": 3}, arrived={"ns/sim/a/world": {}})
    hue = report("hue", 100 * MS, arrived={"ns/a/*": {"ns/a/frame": 2}})
    both = {"camera", "hue"}
    assert barrier_waits_for(100 * MS, {"camera": cam}, both, own) == "hue: no report yet"
    late = report("hue", 60 * MS)
    assert barrier_waits_for(100 * MS, {"camera": cam, "hue": late}, both, own).startswith(
        "hue: at 0.060"
    )
    reports = {"camera": cam, "hue": hue}
    # the camera has not had the world's two readings, the hue detector one frame of three
    assert missing_messages(reports, both, own) == {
        ("camera", "ns/sim/a/world", "ns/sim/a/world"): 2,
        ("hue", "ns/a/*", "ns/a/frame"): 1,
    }
    assert "on their way" in barrier_waits_for(100 * MS, reports, both, own)
    # what was put before its subscriber was up is never waited for
    before = {
        ("camera", "ns/sim/a/world", "ns/sim/a/world"): 2,
        ("hue", "ns/a/*", "ns/a/frame"): 1,
    }
    assert barrier_waits_for(100 * MS, reports, both, own, before) == ""
    hue_all = report("hue", 100 * MS, arrived={"ns/a/*": {"ns/a/frame": 3}})
    cam_all = report(
        "camera",
        100 * MS,
        sent={"ns/a/frame": 3},
        arrived={"ns/sim/a/world": {"ns/sim/a/world": 2}},
    )
    assert barrier_waits_for(100 * MS, {"camera": cam_all, "hue": hue_all}, both, own) == ""


def test_the_barrier_sees_a_key_first_put_late_and_the_simulators_own_counts() -> None:
    """The routes are looked up per set of keys put so far: a key that appears after many
    passes (a service's first detection) is still waited for where a subscription takes it, and
    the simulator's own side needs no report, only its counts."""
    hue = report("hue", 100 * MS, arrived={"ns/a/frame": {"ns/a/frame": 1}})
    fusion = report("fusion", 100 * MS, arrived={"ns/a/det/*": {}})
    reports = {"hue": hue, "fusion": fusion}
    own = OwnCounts("sim", {"ns/a/frame": 1}, {})
    for _ in range(3):  # the same keys, pass after pass
        assert missing_messages(reports, {"hue", "fusion"}, own) == {}
    reports["hue"] = report(
        "hue", 100 * MS, sent={"ns/a/det/hue": 1}, arrived={"ns/a/frame": {"ns/a/frame": 1}}
    )
    assert missing_messages(reports, {"hue", "fusion"}, own) == {
        ("fusion", "ns/a/det/*", "ns/a/det/hue"): 1
    }
    assert "ns/a/det/hue still on their way" in barrier_waits_for(
        100 * MS, reports, {"hue", "fusion"}, own
    )
    reports["fusion"] = report("fusion", 100 * MS, arrived={"ns/a/det/*": {"ns/a/det/hue": 1}})
    assert barrier_waits_for(100 * MS, reports, {"hue", "fusion"}, own) == ""
    # the simulator's own frame that hue has not had yet is waited for too
    assert missing_messages(reports, {"hue", "fusion"}, own._replace(sent={"ns/a/frame": 2})) == {
        ("hue", "ns/a/frame", "ns/a/frame"): 1
    }


def test_next_step_is_the_earliest_timer_or_at_once_for_held_messages() -> None:
    reports = {
        "camera": report("camera", 0, next_ns=100 * MS),
        "motion": report("motion", 0, next_ns=50 * MS),
        "fusion": report("fusion", 0),
    }
    assert next_step_ns(0, reports, 100 * MS) == 50 * MS
    assert next_step_ns(0, {"fusion": report("fusion", 0)}, 100 * MS) == 100 * MS
    reports["fusion"] = report("fusion", 0, pending=1)
    assert next_step_ns(0, reports, 100 * MS) == 1


def test_a_report_asleep_on_the_clock_holds_for_every_step_before_its_deadline() -> None:
    own = report("sim", 0)
    cam = report("camera", 100 * MS, next_ns=200 * MS, asleep=True)
    for t_ns in (100 * MS, 120 * MS, 199 * MS):
        assert barrier_waits_for(t_ns, {"camera": cam}, {"camera"}, own) == ""
    # at its deadline it works: a report of that step is waited for
    assert barrier_waits_for(200 * MS, {"camera": cam}, {"camera"}, own).startswith("camera: at")
    # a service that also waits for messages (not asleep) reports every step
    awake = report("camera", 100 * MS, next_ns=200 * MS)
    assert barrier_waits_for(120 * MS, {"camera": awake}, {"camera"}, own).startswith("camera")
    # asleep or not, what was put for it has to have reached it
    fed = report("camera", 100 * MS, next_ns=200 * MS, asleep=True, arrived={"ns/w": {}})
    own_put = OwnCounts("sim", {"ns/w": 1}, {})
    assert "on their way" in barrier_waits_for(120 * MS, {"camera": fed}, {"camera"}, own_put)


def test_a_service_asleep_on_the_clock_says_nothing_for_the_ticks_before_its_deadline() -> None:
    """A reporter with a barrier in the process: the clock's ticks short of the one thread's
    deadline tell the barrier nothing; a message reaching the service does, and so does the
    tick at its deadline."""
    clock, counts = ManualClock(), Counts()
    told: list[Reporter] = []
    reporter = Reporter(
        "camera",
        clock.now_ns,
        counts,
        publish=lambda r: None,
        stamp=lambda: dict(STAMP),
        held=lambda: 0,
        local=lambda: told.append,
    )
    clock.lockstep = reporter
    stop = threading.Event()
    asleep = threading.Thread(target=clock.sleep_until_ns, args=(100 * MS, stop), daemon=True)
    asleep.start()
    wait_for(lambda: bool(told), timeout_s=5.0)
    first = reporter.pull(fresh=True)
    assert first is not None and first.asleep and first.next_ns == 100 * MS
    told.clear()
    for t_ns in (20 * MS, 40 * MS, 60 * MS):
        clock.set_ns(t_ns)
    assert told == [] and asleep.is_alive()
    counts.arrival("ns/w", "ns/w")  # the world's state reached it: its counts changed
    assert told == [reporter]
    again = reporter.pull()
    assert (
        again is not None
        and again.sim_time_ns == 60 * MS
        and again.arrived == {"ns/w": {"ns/w": 1}}
    )
    told.clear()
    clock.set_ns(100 * MS)  # its deadline: it wakes, and is told of
    asleep.join(timeout=5.0)
    assert not asleep.is_alive() and told
    stop.set()


def _ticker(settings: ServiceSettings, rt: Runtime) -> None:
    """A service of the loop: at 10 Hz on the swarm clock it notes what it sees and puts one."""
    inbox = rt.bus.subscribe(m.ClockTick, "swarmdock/test/in", latest_only=False)
    out = rt.bus.publisher("swarmdock/test/out", latest_only=True)
    seen: list[tuple[int, list[int]]] = []
    rt.detail["seen"] = seen
    for now_ns in rt.ticks(10.0):
        seen.append((now_ns, [r.message.sim_time_ns for r in inbox.take()]))
        out.put(m.ClockTick(**rt.stamp(), sim_time_ns=now_ns, speed=1.0))


def test_a_service_holds_what_arrives_during_a_step_and_says_when_it_is_done(
    router: str, make_bus: Any, run_service: Any
) -> None:
    sim: Bus = make_bus()
    keys = Keys("swarmdock", "apad1")
    reports: list[m.LockstepReport] = []
    lock = threading.Lock()
    got = sim.subscribe(m.LockstepReport, keys.sim_lockstep_all(), latest_only=False)
    clock = sim.publisher(keys.clock(), latest_only=False)

    now = [0]
    done = threading.Event()

    def tick(t_ns: int) -> None:
        now[0] = t_ns
        clock.put(m.ClockTick(**STAMP, sim_time_ns=t_ns, speed=1.0))

    def ticking() -> None:  # the clock said again and again, as the simulator does
        while not done.wait(0.05):
            tick(now[0])

    threading.Thread(target=ticking, daemon=True).start()

    def latest() -> m.LockstepReport | None:
        with lock:
            reports.extend(r.message for r in got.take())
            return reports[-1] if reports else None

    def reported(t_ns: int, **want: Any) -> bool:
        tick(t_ns)
        r = latest()
        return (
            r is not None
            and r.sim_time_ns == t_ns
            and all(getattr(r, k) == v for k, v in want.items())
        )

    settings = client_settings(ServiceSettings, router, clock="sim", sim_lockstep=True)
    svc = run_service("ticker", settings, _ticker)
    assert wait_for(lambda: reported(0, next_ns=100 * MS)), latest()
    first = latest()
    assert first is not None and first.service == "ticker"
    assert first.sent.get("swarmdock/test/out") == 1
    # a message put during step 0 reaches the service (counted) but is held for the next step
    sim.put("swarmdock/test/in", m.ClockTick(**STAMP, sim_time_ns=7, speed=1.0))
    assert wait_for(
        lambda: (
            reported(0)
            and latest().arrived.get("swarmdock/test/in", {}).get("swarmdock/test/in") == 1
        )  # type: ignore[union-attr]
    ), latest()
    assert svc.rt is not None
    seen = svc.rt.detail["seen"]
    assert seen == [(0, [])]
    # the next step: the service wakes, sees the held message, puts, and is done again
    assert wait_for(lambda: reported(100 * MS, next_ns=200 * MS)), latest()
    assert seen == [(0, []), (100 * MS, [7])]
    last = latest()
    assert last is not None and last.sent.get("swarmdock/test/out") == 2
    # the race a tick loses: another service of the loop, already at 200 ms, puts before this
    # one has the tick; the simulator (the clock's sender) puts its reading of 150 ms between
    # the steps. The first is held for the step after 200 ms, wherever the tick is
    other = {**STAMP, "sender_id": "apad1/hue", "publish_ns": 200 * MS}
    sim.put("swarmdock/test/in", m.ClockTick(**other, sim_time_ns=11, speed=1.0))
    world = {**STAMP, "capture_ns": 150 * MS, "publish_ns": 150 * MS}
    sim.put("swarmdock/test/in", m.ClockTick(**world, sim_time_ns=13, speed=1.0))
    assert wait_for(
        lambda: (
            reported(100 * MS)
            and latest().arrived.get("swarmdock/test/in", {}).get("swarmdock/test/in") == 3
        )  # type: ignore[union-attr]
    ), latest()
    assert wait_for(lambda: reported(200 * MS)), latest()
    assert seen[-1] == (200 * MS, [13])
    assert wait_for(lambda: reported(300 * MS)), latest()
    assert seen[-1] == (300 * MS, [11])
    done.set()


def _poller(settings: ServiceSettings, rt: Runtime) -> None:
    """A loop as docking's: a short wait on the bus, then a look at the clock; counts its wakes."""
    rt.detail["wakes"] = 0
    while not rt.stop.is_set():
        rt.bus.wait(0.01)
        rt.detail["wakes"] += 1


def test_in_lockstep_a_short_wait_on_the_bus_ends_only_on_a_tick_or_idle_wait(
    router: str, make_bus: Any, run_service: Any
) -> None:
    """Nothing a service of the loop waits for moves without a tick or a message, which wake it
    (the next step came at once), so its own 10 ms timeout does not wake it 100 times a
    second: at most once per ``IDLE_WAIT_S`` while the world stands still."""
    import time

    from swarmdock.runtime.lockstep import IDLE_WAIT_S

    sim: Bus = make_bus()
    keys = Keys("swarmdock", "apad1")
    clock = sim.publisher(keys.clock(), latest_only=False)
    up = threading.Event()

    def tick(t_ns: int) -> None:
        clock.put(m.ClockTick(**STAMP, sim_time_ns=t_ns, speed=1.0))

    def ticking() -> None:  # the first tick said until the service has it (it starts on it)
        while not up.wait(0.05):
            tick(0)

    threading.Thread(target=ticking, daemon=True).start()
    settings = client_settings(ServiceSettings, router, clock="sim", sim_lockstep=True)
    svc = run_service("poller", settings, _poller)
    up.set()
    assert svc.rt is not None
    rt, detail = svc.rt, svc.rt.detail
    assert wait_for(lambda: "wakes" in detail, 20)
    tick(MS)
    assert wait_for(lambda: rt.clock.now_ns() == MS, 20)
    time.sleep(0.2)  # the tick said until the service started is behind it
    before, t0 = detail["wakes"], time.monotonic()
    time.sleep(1.0)  # the world stands still
    wakes, waited_s = detail["wakes"] - before, time.monotonic() - t0
    assert wakes <= waited_s / IDLE_WAIT_S + 2, (wakes, waited_s)  # 10 ms: ~100 wakes
    assert wakes >= 1, wakes  # it still looks now and then (and would see its stop)


@heavy
@pytest.mark.timeout(300)  # two lockstep trials of whole vehicles: ~45 s here
def test_bench_docking_in_lockstep_gives_one_json_for_one_seed() -> None:
    """The issue's check, small: one trial (the vehicle's services composed in one process,
    lockstep's default, forked from a warm interpreter), then two trials two at a time
    (``--jobs 2``) with every service its own process (``--processes``), each a fresh
    interpreter (``--no-prefork``): the first trial's result is the same to the last digit,
    whatever ran beside it, however the services share processes and however they started."""
    argv = [
        sys.executable,
        "-m",
        "swarmdock.tools",
        "bench",
        "docking",
        "--trials",
        "1",
        "--seed",
        "7",
        "--bands",
        "0",
        "--conditions",
        "calm",
        "--timeout",
        "60",
        "--json",
    ]
    runs = [
        subprocess.run(cmd, capture_output=True, timeout=300, check=True)
        for cmd in (
            argv,
            [*argv[:6], "2", *argv[7:], "--jobs", "2", "--processes", "--no-prefork"],
        )
    ]
    alone, beside = (json.loads(r.stdout) for r in runs)
    # without --logs the services' log lines stay out of the run's output (the band: 20 000)
    assert all(b"service up" not in r.stderr for r in runs), runs[0].stderr[-2000:]
    # stderr is no terminal here: no bar, but a plain line says how far it is, and at the end
    assert b"bench docking: 1/1 trials done (" in runs[0].stderr, runs[0].stderr[-2000:]
    assert b"bench docking: 2/2 trials done (" in runs[1].stderr, runs[1].stderr[-2000:]
    assert len(beside["attempts"]) == 2 and "composed" not in alone
    assert json.dumps(alone["attempts"][0]) == json.dumps(beside["attempts"][0])
    result = alone
    assert result["mode"] == "lockstep" and result["lockstep_stalls"] == 0
    (attempt,) = result["attempts"]
    assert attempt["outcome"] in {"docked", "failed", "timeout"}
    assert attempt["time_to_dock_s"] > 0


def _lockstep_sim(
    router: str,
    make_bus: Any,
    run_service: Any,
    sessions: SharedSessions | None = None,
    **settings: Any,
) -> Any:
    """A stepped lockstep simulator in a thread, and a way to step it (its reply's tick);
    ``sessions``: the session it shares with services composed beside it."""
    from swarmdock.services.sim.config import SimSettings
    from swarmdock.services.sim.main import main as sim_main

    conf = client_settings(
        SimSettings, router, stepped=True, scenario="lake", sim_lockstep=True, **settings
    )
    svc = run_service("sim", conf, sim_main, sessions)
    bus: Bus = make_bus()
    key = svc.rt.keys.sim_step()
    assert wait_for(lambda: bool(list(bus.session.get(key, timeout=0.5))), 10)  # served

    def step(duration_s: float) -> m.ClockTick:
        ask = m.SimStepRequest(**STAMP, duration_s=duration_s)
        return bus.request(key, m.ClockTick, ask, timeout_s=30)

    return svc, step


def test_a_service_on_the_simulators_own_session_hands_its_reports_over_at_the_same_steps(
    router: str, make_bus: Any, run_service: Any
) -> None:
    """Composed as a lockstep trial runs them (the simulator and a service on one session),
    the service's reports skip the bus (no encode, put and decode for each of a trial's
    ~7 600); apart, they go over it. The world steps the same either way."""
    runs = {}
    for composed in (True, False):
        sessions = SharedSessions() if composed else None
        try:
            svc, step = _lockstep_sim(
                router, make_bus, run_service, sessions, lockstep_services=["ticker"]
            )
            conf = client_settings(ServiceSettings, router, clock="sim", sim_lockstep=True)
            ticker = run_service("ticker", conf, _ticker, sessions)
            ends = [step(0.25).sim_time_ns for _ in range(4)]
            runs[composed] = (
                ends,
                [t for t, _ in ticker.rt.detail["seen"]],
                dict(svc.rt.detail["lockstep_reports"]),
                svc.rt.detail["lockstep_steps"],
            )
            ticker.stop()
            svc.stop()
        finally:
            if sessions is not None:
                sessions.close()
    (ends, seen, taken, steps), (ends_apart, seen_apart, taken_apart, steps_apart) = (
        runs[True],
        runs[False],
    )
    assert ends == ends_apart and ends[-1] >= 1_000_000_000
    assert seen == seen_apart and len(seen) >= 10  # its 10 Hz timer, at the same times
    assert steps == steps_apart
    # its reports read by the barrier (before the barrier was up the service may have said a
    # first one on the bus); it sleeps on the clock between its timers, so fewer than a step
    # each (asleep: see test_a_service_asleep_on_the_clock_says_nothing_for_the_ticks...)
    assert taken["handed_over"] >= 1 and taken["on_the_bus"] <= 2, taken
    assert taken_apart["handed_over"] == 0 and taken_apart["on_the_bus"] >= 1, taken_apart


def test_the_lockstep_world_waits_for_a_service_that_never_came_up_only_at_the_start(
    router: str, make_bus: Any, run_service: Any
) -> None:
    """A name in ``lockstep_services`` that never starts is said and dropped after the start
    timeout; the world then steps (no stall counted)."""
    svc, step = _lockstep_sim(
        router, make_bus, run_service, lockstep_services=["ghost"], lockstep_start_timeout_s=1.0
    )
    assert step(0.5).sim_time_ns >= 500_000_000
    assert svc.rt.detail["lockstep_stalls"] == 0
    assert svc.rt.detail["lockstep_steps"] >= 1


def test_a_service_that_is_up_but_never_reports_costs_one_stall_not_one_a_step(
    router: str, make_bus: Any, run_service: Any
) -> None:
    mute = make_bus()
    mute.declare_alive(Keys("swarmdock", "apad1").alive("mute"))  # alive, and silent
    svc, step = _lockstep_sim(
        router,
        make_bus,
        run_service,
        lockstep_services=["mute"],
        lockstep_start_timeout_s=1.0,
        lockstep_timeout_s=1.0,
    )
    assert step(1.0).sim_time_ns >= 1_000_000_000
    assert svc.rt.detail["lockstep_stalls"] == 1  # said once, then no longer waited for


def test_a_messages_step_is_read_from_its_stamp_alone_as_the_full_parse_reads_it() -> None:
    """The stamp at the head of what our encoder writes is read without parsing the rest; any
    other form (spaces, another order, an escape) takes the full parse, and both give the
    same step and sender."""
    now, ahead = 1_000_000_000, 5_000_000_000
    ours = [
        encode(
            m.ClockTick(sender_id="sim", capture_ns=now, publish_ns=now, sim_time_ns=now, speed=1.0)
        ),
        encode(
            m.PanCommand(
                sender_id="apad1/docking",
                capture_ns=1,
                publish_ns=now + 1,
                dock_index=2,
                fine_offset_rad=0.1,
            )
        ),
        encode(
            m.PanCommand(
                sender_id="apad1/docking",
                capture_ns=1,
                publish_ns=now + ahead + 1,
                dock_index=2,
                fine_offset_rad=0.1,
            )
        ),
    ]
    others = [
        json.dumps(json.loads(ours[1]), indent=1).encode(),  # spaces
        json.dumps(dict(reversed(json.loads(ours[1]).items()))).encode(),  # another order
        ours[1].replace(b'"apad1/docking"', b'"apad1\\/docking"'),  # an escape: the same id
        b"not json",
    ]
    for raw in ours:
        assert _stamp_of(raw) is not None, raw
    for raw in others:
        assert _stamp_of(raw) is None, raw
    for raw in ours + others:
        for owner in (None, "sim", "apad1/docking"):
            try:
                ref = _Stamp.model_validate_json(raw)
            except ValueError:
                expected = (now, "")
            else:
                within = ref.sender_id != owner and now < ref.publish_ns <= now + ahead
                expected = (ref.publish_ns if within else now, ref.sender_id)
            assert step_of(raw, now, owner, ahead) == expected, (raw, owner)
    assert step_of(ours[1], now, None, ahead) == (now + 1, "apad1/docking")  # the sender's step
