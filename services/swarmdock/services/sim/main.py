"""``swarmdock sim``: steps the world at a fixed physics rate, paced to ``speed`` x real time,
and publishes the swarm clock, the world's ground truth and the simulated hardware's readings.
One process can be the hardware of several aPads on one water (``vehicles``): each aPad's
readings and commands go under its own vehicle id, so each vehicle's services run unchanged.

It owns the swarm clock, so its own runtime runs on wall time. In lockstep
(``sim_lockstep``) it advances only once every service of the loop has done its work for the
step (:mod:`swarmdock.runtime.lockstep`): a seeded run is then reproducible and as fast as the
machine allows.
"""

from __future__ import annotations

import argparse
import threading
import time
from dataclasses import dataclass
from typing import Any

from swarmdock.runtime.errors import SettingsError
from swarmdock.runtime.lockstep import (
    LOCAL_BARRIERS,
    OwnCounts,
    Reported,
    Reporter,
    Route,
    at_step,
    barrier_waits_for,
    missing_messages,
    next_step_ns,
)
from swarmdock.runtime.service import Runtime, ServiceSpec
from swarmdock.schemas import messages as m
from swarmdock.schemas.codec import decode
from swarmdock.schemas.errors import KeyError_
from swarmdock.schemas.keys import dock_from_key
from swarmdock.schemas.vehicle import DOCK_INDICES
from swarmdock.services.sim.config import SimSettings
from swarmdock.services.sim.loop import Rates, Readings, SimLoop
from swarmdock.sim import scenarios
from swarmdock.sim.world import World


@dataclass
class Hardware:
    """One aPad's simulated hardware on the bus: its loop, readings out, commands in."""

    loop: SimLoop
    world_pub: Any
    imu_pub: Any
    gps_pub: Any
    dock_pubs: list[Any]
    vel_in: Any
    latch_in: Any
    pan_in: Any

    def commands(self) -> None:
        got = self.vel_in.latest()
        self.loop.velocity(got.message if got is not None else None)
        for cmd in self.latch_in.take():
            if dock_from_key(cmd.key) == cmd.message.dock_index:  # the key and body agree
                self.loop.latch(cmd.message)
        for pan_cmd in self.pan_in.take():
            self.loop.pan(pan_cmd.message)

    def publish(self, out: Readings) -> None:
        for pub, msg in (
            (self.world_pub, out.world),
            (self.imu_pub, out.imu),
            (self.gps_pub, out.gps),
        ):
            if msg is not None:
                pub.put(msg)
        for c in out.docks:
            self.dock_pubs[c.dock_index].put(c)


def main(settings: SimSettings, rt: Runtime) -> None:
    world = World(scenarios.build(settings.scenario, settings.seed, settings.scenario_args))
    world.config.physics_dt_s = settings.physics_dt_s
    vehicles = settings.vehicles or [settings.vehicle_id]
    if len(vehicles) != len(world.rigs):
        raise SettingsError(
            f"scenario {settings.scenario!r} has {len(world.rigs)} aPad(s) but vehicles names "
            f"{len(vehicles)} ({', '.join(vehicles)}): give one vehicle id per aPad"
        )
    keys, bus = rt.keys, rt.bus
    rates = Rates(
        world_hz=settings.world_rate_hz,
        imu_hz=settings.imu_rate_hz,
        gps_hz=settings.gps_rate_hz,
        dock_hz=settings.dock_rate_hz,
        amussel_hz=settings.amussel_rate_hz,
    )
    hw: list[Hardware] = []
    for rig, vid in enumerate(vehicles):
        loop = SimLoop(
            world,
            vehicle_id=vid,
            sender_id=rt.sender_id,
            speed=settings.speed,
            rates=rates,
            speed_ref_timeout_s=settings.speed_ref_timeout_s,
            rig=rig,
        )
        v = {"vehicle_id": vid}
        hw.append(
            Hardware(
                loop,
                bus.publisher(keys.sim_world(**v), latest_only=True),
                bus.publisher(keys.sim_imu(**v), latest_only=True),
                bus.publisher(keys.sim_gps(**v), latest_only=True),
                [bus.publisher(keys.sim_dock(i, **v), latest_only=True) for i in DOCK_INDICES],
                bus.subscribe(m.VelocityCommand, keys.sim_velocity(**v), latest_only=True),
                bus.subscribe(m.LatchCommand, keys.sim_latch_all(**v), latest_only=False),
                bus.subscribe(m.PanCommand, keys.sim_pan(**v), latest_only=False),
            )
        )
    hw[0].loop.vehicle_ids = vehicles  # the first aPad's loop reports the aMussels
    clock_pub = bus.publisher(keys.clock(), latest_only=True)
    mussel_pubs = {
        mid: bus.publisher(keys.amussel_status(mid), latest_only=True) for mid in world.amussels
    }
    budget = StepBudget(rt.stop)
    if settings.stepped:
        bus.serve(keys.sim_step(), lambda payload: budget.request(payload, hw[0].loop))
    rt.detail.update(
        scenario=settings.scenario, seed=settings.seed, speed=settings.speed, vehicles=vehicles
    )
    rt.log.info(
        "world ready",
        extra={
            "fields": {"amussels": list(world.amussels), "env": world.env.name, "apads": vehicles}
        },
    )
    advance = Advance(world, hw, mussel_pubs, rt, settings.physics_dt_s)
    if settings.sim_lockstep:
        run_lockstep(settings, rt, advance, clock_pub, budget)
        return
    dt, wall0 = settings.physics_dt_s, time.monotonic()
    if settings.world_epoch == "wall":  # stamps on the wall clock: the world's 0 is now
        epoch_ns = time.time_ns() - hw[0].loop.t_ns  # (its epoch is still 0 here)
        for h in hw:
            h.loop.epoch_ns = epoch_ns
    while not rt.stop.is_set():
        if settings.stepped and not budget.wait_for_budget():
            continue
        for h in hw:
            h.commands()
        advance(clock_pub)
        t = world.t_s
        if advance.duration_reached(settings.duration_s):
            break
        if settings.stepped:
            budget.spend(dt)
            budget.settle()
            continue
        # --- pacing: speed x real time, or as fast as it goes if it cannot keep up ---
        ahead_s = t / settings.speed - (time.monotonic() - wall0)
        if ahead_s > 0:
            rt.stop.wait(ahead_s)
        rt.detail["sim_time_s"] = round(t, 2)
        rt.detail["achieved_speed"] = round(t / max(1e-6, time.monotonic() - wall0), 2)


class Advance:
    """One physics step of the shared world, and every aPad's readings published."""

    def __init__(
        self,
        world: World,
        hw: list[Hardware],
        mussel_pubs: dict[str, Any],
        rt: Runtime,
        dt_s: float,
    ) -> None:
        self.world, self.hw, self.mussel_pubs, self.rt, self.dt_s = world, hw, mussel_pubs, rt, dt_s

    def __call__(self, clock_pub: Any = None) -> Readings:
        """``clock_pub``: the clock ticks first, then the readings (paced mode)."""
        self.world.step(self.dt_s)
        for event in self.world.events:
            self.rt.log.info(event)
        self.world.events.clear()
        outs = [h.loop.readings() for h in self.hw]
        if clock_pub is not None:
            clock_pub.put(outs[0].clock)
        for h, out in zip(self.hw, outs, strict=True):
            h.publish(out)
        for a in outs[0].amussels:
            self.mussel_pubs[a.amussel_id].put(a)
        return outs[0]

    def duration_reached(self, duration_s: float) -> bool:
        t = self.world.t_s
        if duration_s and t >= duration_s:
            self.rt.log.info("duration reached", extra={"fields": {"sim_s": round(t, 2)}})
            return True
        return False


class Barrier:
    """Lockstep: waits at a step until every service of the loop has reported its work done
    for it and nothing put on the bus is still on its way (the loop's services are the wiring's
    that are alive; one that was alive and is gone is no longer waited for, and said)."""

    def __init__(self, settings: SimSettings, rt: Runtime) -> None:
        self.rt = rt
        self.inbox = rt.bus.subscribe(
            m.LockstepReport, rt.keys.sim_lockstep_all(), latest_only=False
        )
        #: reporters in this process (services on the simulator's own session) that changed
        #: since the last pass: the barrier reads their reports itself
        self._changed: dict[int, Reporter] = {}
        self._changed_lock = threading.Lock()
        self._local_services: set[str] = set()
        #: reports taken each way (status: ``lockstep_reports``)
        self.taken = {"handed_over": 0, "on_the_bus": 0}
        self._unserve = LOCAL_BARRIERS.serve(rt.bus.session, rt.keys.sim_lockstep_all(), self._take)
        self.alive = rt.bus.watch_alive(rt.keys.alive_all())
        self.expected = set(settings.lockstep_services) - {rt.name}
        self.reports: dict[str, Reported] = {}
        self.seen: set[str] = set()
        self.gone: set[str] = set()
        self.timeout_s = settings.lockstep_timeout_s
        self.start_timeout_s = settings.lockstep_start_timeout_s
        self.max_step_ns = int(settings.lockstep_max_step_s * 1e9)
        self.steps = 0
        self.stalls = 0
        self.wait_s = 0.0
        #: messages put before their subscriber was up (they never arrive; found at the start)
        self.before_start: dict[Route, int] | None = None
        self._said: tuple[tuple[Route, int], ...] = ()
        self._said_at = 0.0
        #: a liveliness key -> this vehicle's service it names (None: another's, or not ours)
        self._service_of: dict[str, str | None] = {}

    def close(self) -> None:
        """No longer take reports handed over in the process."""
        self._unserve()

    def _take(self, reporter: Reporter) -> None:
        with self._changed_lock:
            self._changed[id(reporter)] = reporter
        self.rt.bus.waker.notify()

    def _take_reports(self) -> None:
        for got in self.inbox.take():
            # a service that hands its reports over no longer says them on the bus (one said
            # there before the barrier was up could arrive after a newer one handed over)
            service = got.message.service
            if service in self.expected and service not in self._local_services:
                self.reports[service] = got.message
                self.taken["on_the_bus"] += 1
        if not self._changed:
            return
        with self._changed_lock:
            changed, self._changed = list(self._changed.values()), {}
        for reporter in changed:
            service = reporter.service
            if service not in self.expected:
                continue
            self._local_services.add(service)
            r = reporter.pull(fresh=service not in self.reports)
            if r is not None:
                self.reports[service] = r
                self.taken["handed_over"] += 1

    def _alive(self) -> set[str]:
        out = set()
        for key in self.alive.alive():
            service = self._service_of.get(key, "")
            if service == "":
                try:
                    vid, service = self.rt.keys.parse_alive(key)
                except KeyError_:
                    service = None
                else:
                    service = service if vid == self.rt.keys.vehicle_id else None
                if len(self._service_of) > 1024:  # tokens that keep changing: stay small
                    self._service_of.clear()
                self._service_of[key] = service  # parsed once: asked on every pass
            if service is not None:
                out.add(service)
        return out

    def _own(self) -> OwnCounts:
        assert self.rt.bus.counts is not None
        sent, arrived = self.rt.bus.counts.snapshot()
        return OwnCounts(self.rt.name, sent, arrived)

    def _settled(self, now: float, missing: dict[Route, int]) -> bool:
        """At the start: every service has reported at the first step and what has not reached
        its subscribers has not changed for a while (it was put before they were up)."""
        said = tuple(sorted(missing.items()))
        if said != self._said:
            self._said, self._said_at = said, now
        return now - self._said_at > self.SETTLE_S

    #: wall seconds of unchanged reports at the start before the world begins
    SETTLE_S = 1.0
    #: the longest the barrier goes without a full pass (liveliness, stalls) while reports
    #: keep waking it
    FULL_PASS_S = 0.1

    def wait(self, t_ns: int, again: Any) -> int:
        """Wait at step ``t_ns``; return the time of the next wait. ``again()`` says the step's
        clock tick again now and then (a service that came up late takes it)."""
        started = time.monotonic()
        limit_s = self.start_timeout_s if self.steps == 0 else self.timeout_s
        said_at = full_at = started
        woke = True
        while not self.rt.stop.is_set():
            self._take_reports()
            if (
                woke
                and self.before_start is not None
                and time.monotonic() - full_at < self.FULL_PASS_S
                and not self._all_at(t_ns)
            ):
                # a report came, and another is still due at this step: nothing else to look
                # at yet (~12 reports a step each wake this loop). A service that left, or a
                # stall, is found on the first pass that no report woke, or within FULL_PASS_S
                woke = self.rt.bus.wait(0.02)
                continue
            full_at = time.monotonic()
            alive = self._alive()
            self.seen |= alive & self.expected
            gone = (self.seen - alive) - self.gone
            if gone:
                self.gone |= gone
                self.rt.log.warning(
                    "lockstep: no longer waiting for services that left",
                    extra={"fields": {"services": sorted(gone)}},
                )
            waiting = self.expected - self.gone
            now = time.monotonic()
            own = self._own()  # this pass's counts, read once
            if self.before_start is None:
                why = barrier_waits_for(t_ns, self.reports, waiting, own, {})
                missing = missing_messages(self.reports, waiting, own)
                if why and "on their way" not in why:
                    pass  # a service is not up yet
                elif not self._settled(now, missing):
                    why = "the services' first reports to settle"
                else:
                    self.before_start = missing
                    self.rt.log.info(
                        "lockstep: every service is up",
                        extra={
                            "fields": {
                                "services": sorted(waiting),
                                "put_before_subscribers": sum(self.before_start.values()),
                            }
                        },
                    )
                    continue
            else:
                why = barrier_waits_for(t_ns, self.reports, waiting, own, self.before_start)
            if not why:
                self.steps += 1
                self.wait_s += now - started
                return next_step_ns(t_ns, {s: self.reports[s] for s in waiting}, self.max_step_ns)
            never = waiting - self.seen
            if now - started > limit_s and never and self.steps == 0:
                self.gone |= never  # named in the wiring, never started: not waited for
                self.rt.log.warning(
                    "lockstep: not waiting for services that never came up",
                    extra={"fields": {"services": sorted(never)}},
                )
                continue
            if now - started > limit_s:
                # one stall per service: it is no longer waited for (the run goes on at the
                # machine's pace, said and counted, instead of 10 s a step)
                self.stalls += 1
                culprit = why.split(":", 1)[0]
                if culprit in waiting:
                    self.gone.add(culprit)
                self.rt.log.warning(
                    "lockstep: going on without a service (this run is not reproducible)",
                    extra={
                        "fields": {
                            "sim_s": round(t_ns * 1e-9, 3),
                            "waiting_for": why,
                            "no_longer_waited_for": culprit,
                        }
                    },
                )
                self.steps += 1
                return t_ns + 1
            if now - said_at > 0.5:
                again()
                said_at = now
            woke = self.rt.bus.wait(0.02)
        return t_ns + 1

    def _all_at(self, t_ns: int) -> bool:
        """Every service waited for has reported at step ``t_ns`` (what it reported is then
        checked in full)."""
        reports = self.reports
        for service in self.expected:
            if service in self.gone:
                continue
            r = reports.get(service)
            if r is None or not at_step(r, t_ns):
                return False
        return True


def run_lockstep(
    settings: SimSettings,
    rt: Runtime,
    advance: Advance,
    clock_pub: Any,
    budget: StepBudget,
) -> None:
    """The lockstep loop: at each wait the clock ticks and every service does its work for
    that time; then the world runs (commands read once) up to the next service's timer."""
    barrier = Barrier(settings, rt)
    try:
        _run_lockstep(settings, rt, advance, clock_pub, budget, barrier)
    finally:
        barrier.close()


def _run_lockstep(
    settings: SimSettings,
    rt: Runtime,
    advance: Advance,
    clock_pub: Any,
    budget: StepBudget,
    barrier: Barrier,
) -> None:
    loop0 = advance.hw[0].loop
    rt.detail["lockstep_waiting_for"] = sorted(barrier.expected)
    wall0 = time.monotonic()
    while not rt.stop.is_set():
        clock_pub.put(loop0.tick())
        next_ns = barrier.wait(loop0.t_ns, lambda: clock_pub.put(loop0.tick()))
        budget.settle()
        rt.detail.update(
            sim_time_s=round(loop0.world.t_s, 2),
            achieved_speed=round(loop0.world.t_s / max(1e-6, time.monotonic() - wall0), 2),
            lockstep_steps=barrier.steps,
            lockstep_stalls=barrier.stalls,
            lockstep_wait_s=round(barrier.wait_s, 2),
            lockstep_reports=dict(barrier.taken),
        )
        if advance.duration_reached(settings.duration_s):
            break
        if settings.stepped:
            said_at = time.monotonic()
            while not rt.stop.is_set() and not budget.wait_for_budget():
                if time.monotonic() - said_at > 0.5:  # paused: the clock is said again
                    clock_pub.put(loop0.tick(paused=True))
                    said_at = time.monotonic()
        for h in advance.hw:
            h.commands()
        while not rt.stop.is_set():
            advance()
            if settings.stepped:
                budget.spend(advance.dt_s)
            if (
                loop0.t_ns >= next_ns
                or (settings.stepped and budget.spent())
                or (settings.duration_s and loop0.world.t_s >= settings.duration_s)
            ):
                break
    rt.log.info(
        "lockstep: done",
        extra={
            "fields": {
                "sim_s": round(loop0.world.t_s, 2),
                "wall_s": round(time.monotonic() - wall0, 2),
                "steps": barrier.steps,
                "barrier_wait_s": round(barrier.wait_s, 2),
                "stalls": barrier.stalls,
            }
        },
    )


class StepBudget:
    """Stepped mode: step requests add simulated time to a budget; each reply waits until the
    loop has spent it and settled (lockstep: the services have done their work for the time
    reached), so the asker knows the world has advanced."""

    def __init__(self, stop: threading.Event) -> None:
        self.stop = stop
        self.budget_s = 0.0
        self.unsettled = False
        self.cond = threading.Condition()

    def request(self, payload: bytes, loop: SimLoop) -> m.ClockTick:
        req = decode(m.SimStepRequest, payload)
        with self.cond:
            self.budget_s += req.duration_s
            self.cond.notify_all()
            while (self.budget_s > 1e-9 or self.unsettled) and not self.stop.is_set():
                self.cond.wait(0.5)
        return loop.tick(paused=True)

    def spent(self) -> bool:
        with self.cond:
            return self.budget_s <= 1e-9

    def settle(self) -> None:
        with self.cond:
            if self.budget_s <= 1e-9:
                self.unsettled = False
                self.cond.notify_all()

    def wait_for_budget(self) -> bool:
        with self.cond:
            if self.budget_s <= 1e-9:
                self.cond.wait(0.1)
                return False
            return True

    def spend(self, dt_s: float) -> None:
        with self.cond:
            self.budget_s -= dt_s
            self.unsettled = True
            if self.budget_s <= 1e-9:
                self.budget_s = 0.0


def _flags(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("simulation")
    g.add_argument("--scenario", help="demo | lake | lagoon | trial")
    g.add_argument("--seed", type=int)
    g.add_argument("--speed", type=float, help="simulated seconds per wall second")
    g.add_argument("--duration", type=float, dest="duration_s", help="stop after N sim seconds")
    g.add_argument(
        "--stepped",
        action="store_true",
        default=None,
        help="advance only on step requests (<ns>/sim/<vehicle>/step)",
    )


def _apply(args: argparse.Namespace) -> dict[str, Any]:
    return {
        k: getattr(args, k)
        for k in ("scenario", "seed", "speed", "duration_s", "stepped")
        if getattr(args, k, None) is not None
    }


SPEC = ServiceSpec(
    "sim",
    SimSettings,
    main,
    add_flags=_flags,
    apply_flags=_apply,
    description="Simulated world: an aPad with four docks, aMussels, water "
    "and weather; publishes the swarm clock and the simulated "
    "hardware over Zenoh.",
)


def entry(argv: list[str]) -> int:
    return SPEC.entry(argv)
