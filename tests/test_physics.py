from __future__ import annotations

import math

import numpy as np
import pytest

from swarmdock.sim.physics import (
    AMusselBody,
    APadBody,
    Environment,
    HullParams,
    Waves,
    steady_speed_mps,
    thruster_allocation,
)
from swarmdock.sim.world import AMusselSpec, World, WorldConfig

CALM = Environment("still", wave_height_m=0.0, wind_mps=0.0)


def test_allocation_reaches_every_direction() -> None:
    B = thruster_allocation(HullParams())
    assert np.linalg.matrix_rank(B) == 3


def test_steady_surge_under_constant_thrust_matches_closed_form() -> None:
    params = HullParams()
    body = APadBody(params)
    B = thruster_allocation(params)
    f = np.linalg.pinv(B) @ np.array([20.0, 0.0, 0.0])  # 20 N forward, no sway, no yaw moment
    for _ in range(3000):
        body.step(f, CALM, 0.01, B)
    assert body.nu[0] == pytest.approx(steady_speed_mps(params, 20.0), rel=1e-3)
    assert abs(body.nu[1]) < 1e-6 and abs(body.nu[2]) < 1e-6


@pytest.mark.parametrize("heading", [0.0, 1.0, -2.5])
def test_unpowered_aPad_drifts_at_the_current(heading: float) -> None:
    # the air moves with the water, so no air drag holds the hull back
    env = Environment(
        "current",
        current_mps=0.2,
        current_dir_rad=0.7,
        wind_mps=0.2,
        wind_dir_rad=0.7,
        wave_height_m=0.0,
    )
    params = HullParams()
    body = APadBody(params, yaw_rad=heading)
    B = thruster_allocation(params)
    n0, e0 = body.north_m, body.east_m
    for _ in range(6000):
        body.step(np.zeros(4), env, 0.01, B)
    n1, e1 = body.north_m, body.east_m
    for _ in range(1000):
        body.step(np.zeros(4), env, 0.01, B)
    speed = math.hypot(body.north_m - n1, body.east_m - e1) / 10.0
    assert speed == pytest.approx(0.2, rel=1e-3)
    assert math.atan2(body.east_m - e1, body.north_m - n1) == pytest.approx(0.7, abs=1e-3)
    del n0, e0


def test_free_aMussel_drifts_at_the_current_and_anchored_one_stays_on_its_rope() -> None:
    env = Environment("current", current_mps=0.15, current_dir_rad=-1.0, wave_height_m=0.0)
    waves = Waves(env, np.random.default_rng(0))
    free = AMusselBody("a")
    held = AMusselBody("b", anchor_ne=(0.0, 0.0), rope_m=0.5)
    for i in range(3000):
        free.step(env, waves, i * 0.02, 0.02, charging=False)
        held.step(env, waves, i * 0.02, 0.02, charging=False)
    assert float(np.hypot(*free.vel_ne)) == pytest.approx(0.15, rel=1e-3)
    assert math.hypot(held.north_m, held.east_m) == pytest.approx(0.5, abs=1e-6)


def _world_with_mussel_at(radial_m: float, lateral_m: float, heave_m: float = 0.0) -> World:
    cfg = WorldConfig(env=CALM, amussels=[AMusselSpec("m1", 0.0, 0.0)], seed=0)
    w = World(cfg)
    slot = cfg.dock.slot_radius_m
    body = w.amussels["m1"]
    body.north_m, body.east_m = slot + radial_m, lateral_m  # dock 0 faces north at yaw 0
    body.heave_m = heave_m
    return w


@pytest.mark.parametrize(
    ("radial", "lateral", "heave", "captured"),
    [
        (0.05, 0.0, 0.0, True),
        (0.05, 0.17, 0.0, True),
        (0.05, 0.19, 0.0, False),  # outside +-180 mm horizontally
        (0.05, -0.19, 0.0, False),
        (0.05, 0.0, 0.045, True),
        (0.05, 0.0, 0.06, False),  # outside 50 mm vertically
        (0.40, 0.0, 0.0, False),  # not in the prongs at all
    ],
)
def test_capture_rule(radial: float, lateral: float, heave: float, captured: bool) -> None:
    w = _world_with_mussel_at(radial, lateral, heave)
    ok, _seated, why = w.capture_check(0, w.amussels["m1"])
    assert ok is captured, why


def test_latch_capture_then_charging_rising_edge_then_release() -> None:
    w = _world_with_mussel_at(0.05, 0.02)
    w.amussels["m1"].step = lambda *a, **k: None  # type: ignore[method-assign]  # hold it still
    w.command_latch(0, close=True)
    states = []
    for _ in range(200):
        w.step(0.02)
        states.append(w.dock_reading(0)[1])
    assert w.docks[0].amussel_id == "m1"
    first_charge = states.index(True)
    coil_delay_steps = (w.config.dock.latch_close_s + w.config.dock.coil_delay_s) / 0.02
    assert first_charge == pytest.approx(coil_delay_steps, abs=2)
    assert not any(states[:first_charge]) and all(states[first_charge:])
    w.command_latch(0, close=False)
    for _ in range(50):
        w.step(0.02)
    assert w.docks[0].amussel_id is None and w.amussels["m1"].mode == "surface"
    assert not w.dock_reading(0)[1]


def test_badly_seated_aMussel_is_held_but_does_not_charge() -> None:
    w = _world_with_mussel_at(0.05, 0.165)  # inside the prongs, outside the coil seat
    w.amussels["m1"].step = lambda *a, **k: None  # type: ignore[method-assign]
    w.command_latch(0, close=True)
    for _ in range(200):
        w.step(0.02)
    assert w.docks[0].amussel_id == "m1"
    assert not w.dock_reading(0)[1]


def test_speed_controller_tracks_references() -> None:
    w = World(WorldConfig(env=CALM, seed=0))
    w.set_speed_refs(0.25, -0.1, 0.3)
    for _ in range(1500):
        w.step(0.02)
    assert w.apad.nu == pytest.approx([0.25, -0.1, 0.3], abs=0.01)


def test_same_seed_same_world() -> None:
    def run(seed: int) -> tuple[float, float]:
        from swarmdock.sim import scenarios

        w = World(scenarios.lagoon(seed))
        w.set_speed_refs(0.2, 0.0, 0.1)
        for _ in range(500):
            w.step(0.02)
        b = w.amussels["amussel1"]
        return b.north_m, w.apad.yaw_rad

    assert run(3) == run(3)
    assert run(3) != run(4)


def test_sim_loop_publishes_at_its_rates_and_its_speed_controller_times_out() -> None:
    from swarmdock.schemas import messages as m
    from swarmdock.services.sim.loop import Rates, SimLoop
    from swarmdock.sim import scenarios
    from swarmdock.sim.world import World

    loop = SimLoop(
        World(scenarios.build("ahead", 3, {})),
        vehicle_id="apad1",
        sender_id="apad1/sim",
        speed=1.0,
        rates=Rates(world_hz=10, imu_hz=20, gps_hz=2, dock_hz=10, amussel_hz=1),
        speed_ref_timeout_s=0.5,
    )
    stamp = {"sender_id": "t", "capture_ns": 0, "publish_ns": 0}
    loop.velocity(m.VelocityCommand(**stamp, surge_mps=0.5, sway_mps=0.0, yaw_rate_radps=0.0))
    assert loop.world.nu_ref.tolist() == [0.5, 0.0, 0.0]
    counts = {"world": 0, "imu": 0, "gps": 0, "docks": 0}
    for _ in range(50):  # 1 s at 50 Hz
        loop.velocity(None)
        out = loop.step(0.02)
        counts["world"] += out.world is not None
        counts["imu"] += out.imu is not None
        counts["gps"] += out.gps is not None
        counts["docks"] += len(out.docks)
        assert out.clock.sim_time_ns == loop.t_ns
    # 1 s of simulated time, both ends included: each reading rate_hz times, plus one
    assert counts == {"world": 11, "imu": 21, "gps": 3, "docks": 44}
    # no references for more than 0.5 s: the speed controller's watchdog zeroed them
    assert loop.world.nu_ref.tolist() == [0.0, 0.0, 0.0]


@pytest.mark.parametrize("seed", range(20))
def test_a_trials_decoy_is_another_amussel_away_from_the_one_asked_for(seed: int) -> None:
    from swarmdock.sim import scenarios

    plain = scenarios.trial(seed, distance_m=6.0, condition="calm")
    with_decoy = scenarios.trial(seed, distance_m=6.0, condition="calm", decoy=True)
    target, decoy = with_decoy.amussels
    assert with_decoy.amussels[:1] == plain.amussels and decoy.amussel_id == "amussel2"
    # the rest of the trial is drawn as without it: the same seeds give the same attempt
    assert (with_decoy.apad_yaw_rad, with_decoy.distractors, with_decoy.env) == (
        plain.apad_yaw_rad,
        plain.distractors,
        plain.env,
    )
    assert 1.5 <= math.hypot(decoy.north_m, decoy.east_m) <= 5.0
    apart = math.atan2(decoy.east_m, decoy.north_m) - math.atan2(target.east_m, target.north_m)
    assert abs(math.atan2(math.sin(apart), math.cos(apart))) >= math.pi / 3 - 1e-9
