"""The sim service over real Zenoh: the stepped clock."""

from __future__ import annotations

from typing import Any

import pytest

from swarmdock.runtime.clock import BusClock
from swarmdock.schemas import messages as m
from swarmdock.services.sim.config import SimSettings
from swarmdock.services.sim.main import main as sim_main

from .conftest import client_settings, wait_for


def test_stepped_sim_advances_only_when_asked(router: str, make_bus: Any, run_service: Any) -> None:
    settings = client_settings(SimSettings, router, stepped=True, scenario="lake")
    svc = run_service("sim", settings, sim_main)
    bus = make_bus()
    clock = BusClock()
    bus.subscribe_raw(svc.rt.keys.clock(), clock.on_payload)
    stamp = {"sender_id": "apad1/test", "capture_ns": 0, "publish_ns": 0}
    key = svc.rt.keys.sim_step()
    assert wait_for(lambda: bool(list(bus.session.get(key, timeout=0.5))), 10)  # served
    tick = bus.request(key, m.ClockTick, m.SimStepRequest(**stamp, duration_s=1.0), timeout_s=30)
    first = tick.sim_time_ns
    assert first >= 1_000_000_000
    assert wait_for(lambda: clock.now_ns() == first, 5)
    assert not wait_for(lambda: clock.now_ns() != first, 0.5)  # no request: time stands still
    tick = bus.request(key, m.ClockTick, m.SimStepRequest(**stamp, duration_s=0.5), timeout_s=30)
    assert tick.sim_time_ns - first == pytest.approx(500_000_000, abs=20_000_001)
    assert tick.paused


def test_a_world_on_the_wall_clock_stamps_every_reading_with_wall_time(
    router: str, make_bus: Any, run_service: Any
) -> None:
    """world_epoch=wall: services on their own wall clocks (as on a real aPad) read fresh
    hardware from the simulator, with no swarm clock to follow."""
    import time

    settings = client_settings(SimSettings, router, scenario="lake", world_epoch="wall")
    svc = run_service("sim", settings, sim_main)
    bus = make_bus()
    imu = bus.subscribe(m.ImuSample, svc.rt.keys.sim_imu(), latest_only=True)
    world = bus.subscribe(m.SimWorldState, svc.rt.keys.sim_world(), latest_only=True)
    got: dict[str, Any] = {}

    def both() -> bool:
        for name, inbox in (("imu", imu), ("world", world)):
            r = inbox.latest()
            if r is not None:
                got[name] = (r.message, time.time_ns())
        return len(got) == 2

    assert wait_for(both, 15)
    for name, (msg, at_ns) in got.items():
        assert abs(msg.capture_ns - at_ns) < 2_000_000_000, name  # wall time, not time since 0
    assert abs(got["world"][0].sim_time_ns - got["world"][1]) < 2_000_000_000


def test_a_world_on_the_wall_clock_runs_in_real_time_only() -> None:
    for bad in ({"speed": 2.0}, {"stepped": True}, {"sim_lockstep": True}):
        with pytest.raises(ValueError, match="world_epoch='wall'"):
            SimSettings(world_epoch="wall", **bad)
    assert SimSettings(world_epoch="wall").speed == 1.0
