"""``swarmdock sim``: steps the world at a fixed physics rate, paced to ``speed`` x real time,
and publishes the swarm clock, the world's ground truth and the simulated hardware's readings.
One process can be the hardware of several aPads on one water (``vehicles``): each aPad's
readings and commands go under its own vehicle id, so each vehicle's services run unchanged.

It owns the swarm clock, so its own runtime runs on wall time.
"""

from __future__ import annotations

import argparse
import threading
import time
from dataclasses import dataclass
from typing import Any

from swarmdock.runtime.errors import SettingsError
from swarmdock.runtime.service import Runtime, ServiceSpec
from swarmdock.schemas import messages as m
from swarmdock.schemas.codec import decode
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
    dt, wall0 = settings.physics_dt_s, time.monotonic()
    while not rt.stop.is_set():
        if settings.stepped and not budget.wait_for_budget():
            continue
        for h in hw:
            h.commands()
        world.step(dt)
        for event in world.events:
            rt.log.info(event)
        world.events.clear()
        outs = [h.loop.readings() for h in hw]
        clock_pub.put(outs[0].clock)
        for h, out in zip(hw, outs, strict=True):
            h.publish(out)
        for a in outs[0].amussels:
            mussel_pubs[a.amussel_id].put(a)
        t = world.t_s
        if settings.duration_s and t >= settings.duration_s:
            rt.log.info("duration reached", extra={"fields": {"sim_s": round(t, 2)}})
            break
        if settings.stepped:
            budget.spend(dt)
            continue
        # --- pacing: speed x real time, or as fast as it goes if it cannot keep up ---
        ahead_s = t / settings.speed - (time.monotonic() - wall0)
        if ahead_s > 0:
            rt.stop.wait(ahead_s)
        rt.detail["sim_time_s"] = round(t, 2)
        rt.detail["achieved_speed"] = round(t / max(1e-6, time.monotonic() - wall0), 2)


class StepBudget:
    """Stepped mode: step requests add simulated time to a budget; each reply waits until the
    loop has spent it (so the asker knows the world has advanced)."""

    def __init__(self, stop: threading.Event) -> None:
        self.stop = stop
        self.budget_s = 0.0
        self.cond = threading.Condition()

    def request(self, payload: bytes, loop: SimLoop) -> m.ClockTick:
        req = decode(m.SimStepRequest, payload)
        with self.cond:
            self.budget_s += req.duration_s
            self.cond.notify_all()
            while self.budget_s > 1e-9 and not self.stop.is_set():
                self.cond.wait(0.5)
        return loop.tick(paused=True)

    def wait_for_budget(self) -> bool:
        with self.cond:
            if self.budget_s <= 1e-9:
                self.cond.wait(0.1)
                return False
            return True

    def spend(self, dt_s: float) -> None:
        with self.cond:
            self.budget_s -= dt_s
            if self.budget_s <= 1e-9:
                self.budget_s = 0.0
                self.cond.notify_all()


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
