"""``swarmdock sim``: steps the world at a fixed physics rate, paced to ``speed`` x real time,
and publishes the swarm clock, the world's ground truth and the simulated hardware's readings.

It owns the swarm clock, so its own runtime runs on wall time.
"""

from __future__ import annotations

import argparse
import threading
import time
from typing import Any

from swarmdock.runtime.service import Runtime, service_entry
from swarmdock.schemas import messages as m
from swarmdock.schemas.codec import decode
from swarmdock.schemas.keys import dock_from_key
from swarmdock.schemas.vehicle import DOCK_INDICES
from swarmdock.services.sim.config import SimSettings
from swarmdock.sim import scenarios
from swarmdock.sim.world import World

_LATCH = {
    "open": m.LatchState.OPEN,
    "closing": m.LatchState.CLOSING,
    "closed": m.LatchState.CLOSED,
    "opening": m.LatchState.OPENING,
}


class _Every:
    """True once per period of simulated time."""

    def __init__(self, rate_hz: float) -> None:
        self.period_s = 1.0 / rate_hz
        self.next_s = 0.0

    def due(self, t_s: float) -> bool:
        if t_s + 1e-9 >= self.next_s:
            self.next_s = max(self.next_s + self.period_s, t_s)
            return True
        return False


def main(settings: SimSettings, rt: Runtime) -> None:
    world = World(scenarios.build(settings.scenario, settings.seed, settings.scenario_args))
    world.config.physics_dt_s = settings.physics_dt_s
    keys, bus = rt.keys, rt.bus
    sender = rt.sender_id
    clock_pub = bus.publisher(keys.clock(), latest_only=True)
    world_pub = bus.publisher(keys.sim_world(), latest_only=True)
    imu_pub = bus.publisher(keys.sim_imu(), latest_only=True)
    gps_pub = bus.publisher(keys.sim_gps(), latest_only=True)
    dock_pubs = [bus.publisher(keys.sim_dock(i), latest_only=True) for i in DOCK_INDICES]
    mussel_pubs = {
        mid: bus.publisher(keys.amussel_status(mid), latest_only=True) for mid in world.amussels
    }
    vel_in = bus.subscribe(m.VelocityCommand, keys.sim_velocity(), latest_only=True)
    latch_in = bus.subscribe(m.LatchCommand, keys.sim_latch_all(), latest_only=False)
    pan_in = bus.subscribe(m.PanCommand, keys.sim_pan(), latest_only=False)
    every = {
        "world": _Every(settings.world_rate_hz),
        "imu": _Every(settings.imu_rate_hz),
        "gps": _Every(settings.gps_rate_hz),
        "dock": _Every(settings.dock_rate_hz),
        "mussel": _Every(settings.amussel_rate_hz),
    }
    last_ref_s = -1e9
    dt = settings.physics_dt_s
    wall0 = time.monotonic()
    rt.detail.update(scenario=settings.scenario, seed=settings.seed, speed=settings.speed)

    def stamp() -> dict[str, Any]:
        t_ns = int(round(world.t_s * 1e9))
        return {"sender_id": sender, "capture_ns": t_ns, "publish_ns": t_ns}

    rt.log.info(
        "world ready", extra={"fields": {"amussels": list(world.amussels), "env": world.env.name}}
    )
    # stepped mode: step requests add to a budget of sim time; each reply waits until it is spent
    budget = {"s": 0.0}
    budget_cond = threading.Condition()

    def on_step(payload: bytes) -> m.ClockTick:
        req = decode(m.SimStepRequest, payload)
        with budget_cond:
            budget["s"] += req.duration_s
            budget_cond.notify_all()
            while budget["s"] > 1e-9 and not rt.stop.is_set():
                budget_cond.wait(0.5)
        t_ns = int(round(world.t_s * 1e9))
        return m.ClockTick(**stamp(), sim_time_ns=t_ns, speed=settings.speed, paused=True)

    if settings.stepped:
        bus.serve(keys.sim_step(), on_step)
    while not rt.stop.is_set():
        if settings.stepped:
            with budget_cond:
                if budget["s"] <= 1e-9:
                    budget_cond.wait(0.1)
                    continue
        # --- commands from the simulated hardware's drivers ---
        got = vel_in.latest()
        if got is not None:
            c = got.message
            world.set_speed_refs(c.surge_mps, c.sway_mps, c.yaw_rate_radps)
            last_ref_s = world.t_s
        elif world.t_s - last_ref_s > settings.speed_ref_timeout_s:
            world.set_speed_refs(0.0, 0.0, 0.0)  # the speed controller's watchdog
        for cmd in latch_in.take():
            if dock_from_key(cmd.key) == cmd.message.dock_index:
                world.command_latch(
                    cmd.message.dock_index, cmd.message.action == m.LatchAction.CLOSE
                )
        for pan_cmd in pan_in.take():
            world.command_pan(pan_cmd.message.dock_index, pan_cmd.message.fine_offset_rad)
        # --- physics ---
        world.step(dt)
        for event in world.events:
            rt.log.info(event)
        world.events.clear()
        t = world.t_s
        clock_pub.put(m.ClockTick(**stamp(), sim_time_ns=int(round(t * 1e9)), speed=settings.speed))
        if every["world"].due(t):
            world_pub.put(
                world.snapshot(
                    apad_id=settings.vehicle_id, sender_id=sender, now_ns=int(round(t * 1e9))
                )
            )
        if every["imu"].due(t):
            imu_pub.put(m.ImuSample.model_validate({**stamp(), **world.imu()}))
        if every["gps"].due(t):
            n, e, std = world.gps()
            gps_pub.put(m.GpsFix(**stamp(), north_m=n, east_m=e, std_m=std, rtk=world.config.rtk))
        if every["dock"].due(t):
            for i in DOCK_INDICES:
                latch, charging, volts, amps, mid = world.dock_reading(i)
                dock_pubs[i].put(
                    m.ChargeStatus(
                        **stamp(),
                        dock_index=i,
                        latch=_LATCH[latch],
                        charging=charging,
                        coil_voltage_v=volts,
                        coil_current_a=amps,
                        amussel_id=mid,
                    )
                )
        if every["mussel"].due(t):
            for mid, body in world.amussels.items():
                dock = world.dock_of(mid)
                mussel_pubs[mid].put(
                    m.AMusselStatus(
                        **stamp(),
                        amussel_id=mid,
                        mode=m.AMusselMode(body.mode),
                        battery_soc=body.soc,
                        battery_voltage_v=body.voltage_v(),
                        north_m=body.north_m,
                        east_m=body.east_m,
                        docked_to=settings.vehicle_id if dock else None,
                        charging=bool(dock and dock.charging(world.config.dock)),
                    )
                )
        if settings.duration_s and t >= settings.duration_s:
            rt.log.info("duration reached", extra={"fields": {"sim_s": round(t, 2)}})
            break
        if settings.stepped:
            with budget_cond:
                budget["s"] -= dt
                if budget["s"] <= 1e-9:
                    budget["s"] = 0.0
                    budget_cond.notify_all()
            continue
        # --- pacing: speed x real time, or as fast as it goes if it cannot keep up ---
        ahead_s = t / settings.speed - (time.monotonic() - wall0)
        if ahead_s > 0:
            rt.stop.wait(ahead_s)
        rt.detail["sim_time_s"] = round(t, 2)
        rt.detail["achieved_speed"] = round(t / max(1e-6, time.monotonic() - wall0), 2)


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


def entry(argv: list[str]) -> int:
    return service_entry(
        "sim",
        SimSettings,
        main,
        argv=argv,
        add_flags=_flags,
        apply_flags=_apply,
        description="Simulated world: an aPad with four docks, aMussels, water "
        "and weather; publishes the swarm clock and the simulated "
        "hardware over Zenoh.",
    )
