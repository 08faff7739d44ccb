from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import pytest

from swarmdock.schemas import messages as m
from swarmdock.schemas.vehicle import dock_bearing_rad
from swarmdock.services.align.alignment import DockAligner
from swarmdock.services.docking.fsm import DockingMachine, Inputs
from swarmdock.services.docking.guidance import (
    CALM,
    TURBULENT,
    dock_velocity,
    surge_ref_mps,
    yaw_rate_ref_radps,
)
from swarmdock.services.docking.params import MachineParams
from swarmdock.services.hue.detector import HueDetector
from swarmdock.services.motion.condition import ConditionSwitch
from swarmdock.services.motion.watchdog import CommandWatchdog
from swarmdock.sim.render import Renderer

from .conftest import client_settings, frame_header, wait_for
from .test_perception import scene

P = m.DockingPhase
S = 1_000_000_000


def st(t_s: float) -> dict[str, object]:
    ns = int(t_s * S)
    return {"sender_id": "apad1/t", "capture_ns": ns, "publish_ns": ns}


def imu_at(t_s: float, *, yaw_rad: float) -> m.ImuSample:
    return m.ImuSample(
        **st(t_s),  # type: ignore[arg-type]
        roll_rad=0.0,
        pitch_rad=0.0,
        yaw_rad=yaw_rad,
        roll_rate_radps=0.0,
        pitch_rate_radps=0.0,
        yaw_rate_radps=0.0,
        accel_x_mps2=0.0,
        accel_y_mps2=0.0,
        accel_z_mps2=-9.81,
    )


def test_guidance_laws_table_1() -> None:
    assert surge_ref_mps(0.0, CALM) == pytest.approx(0.25)
    assert surge_ref_mps(0.245, CALM) == pytest.approx(0.25 * math.exp(-0.5))
    assert surge_ref_mps(-0.35, TURBULENT) == pytest.approx(0.3 * math.exp(-0.5))
    assert yaw_rate_ref_radps(0.5, CALM) == pytest.approx(0.35 * math.tanh(0.5))
    assert yaw_rate_ref_radps(-1.0, TURBULENT) == pytest.approx(-0.4 * math.tanh(1.0))
    assert (CALM.r_search_radps, TURBULENT.r_search_radps) == (0.3, 0.4)
    assert (CALM.consecutive_frames, TURBULENT.consecutive_frames) == (6, 3)


@pytest.mark.parametrize(
    ("dock", "expect"), [(0, (0.2, 0.0)), (1, (0.0, 0.2)), (2, (-0.2, 0.0)), (3, (0.0, -0.2))]
)
def test_dock_rotation(dock: int, expect: tuple[float, float]) -> None:
    assert dock_velocity(0.2, dock) == pytest.approx(expect, abs=1e-12)


class Rig:
    """Feeds the machine fresh inputs on a simulated timeline."""

    def __init__(self, **params: object) -> None:
        self.mc = DockingMachine(MachineParams(**params))  # type: ignore[arg-type]
        self.t = 10.0
        self.charging = {i: False for i in range(4)}
        self.latch = {i: m.LatchState.OPEN for i in range(4)}
        self.track: tuple[bool, float, float] | None = (False, 0.0, 0.0)  # fusion: no target
        self.pan_moving = False
        self.missing: tuple[str, ...] = ()
        self.stale_track = False
        self.alignment: float | None = 0.0

    def inputs(self) -> Inputs:
        s = st(self.t)
        track = None
        if self.track is not None:
            valid, ex, ey = self.track
            ts = st(self.t - 2.0) if self.stale_track else s
            track = m.Track(**ts, valid=valid, ex_norm=ex, ey_norm=ey)  # type: ignore[arg-type]
        charge = {
            i: m.ChargeStatus(
                **s,
                dock_index=i,
                latch=self.latch[i],
                charging=self.charging[i],
                amussel_id=getattr(self, "board", {}).get(i),
            )  # type: ignore[arg-type]
            for i in range(4)
        }
        dock = self.mc.attempt.dock_index if self.mc.attempt else 0
        pan = m.PanState(
            **s,
            angle_rad=0.0,
            target_angle_rad=0.0,
            dock_index=dock,  # type: ignore[arg-type]
            moving=self.pan_moving,
        )
        align = None
        if self.alignment is not None:
            align = m.PanAlignment(**s, dock_index=dock, found=True, offset_rad=self.alignment)  # type: ignore[arg-type]
        return Inputs(int(self.t * S), track, charge, pan, align, self.missing)

    def step(self, dt: float = 0.1):  # type: ignore[no-untyped-def]
        self.t += dt
        return self.mc.step(self.inputs())

    def run_until(self, phase: m.DockingPhase, limit_s: float = 30.0):  # type: ignore[no-untyped-def]
        end = self.t + limit_s
        while self.t < end:
            out = self.step()
            if self.mc.phase == phase:
                return out
        raise AssertionError(f"never reached {phase}, stuck in {self.mc.phase}")

    def dock(self, dock: int = 1) -> None:
        reply = self.mc.command(
            m.DockingAction.DOCK, dock_index=dock, amussel_id="m1", now_s=self.t
        )
        assert reply.ok, reply.message


def test_full_attempt_search_approach_grasp_docked_on_rising_edge() -> None:
    rig = Rig()
    rig.dock(1)
    assert rig.mc.phase == P.PAN
    out = rig.run_until(P.SEARCH)
    out = rig.step()
    assert out.yaw_rate_radps == pytest.approx(0.3) and out.surge_mps == 0.0
    rig.track = (True, 0.2, 0.1)
    out = rig.step()
    assert rig.mc.phase == P.APPROACH
    # dock 1 is starboard: the surge reference turns into sway
    assert out.sway_mps == pytest.approx(surge_ref_mps(0.2, CALM)) and abs(out.surge_mps) < 1e-12
    assert out.yaw_rate_radps == pytest.approx(yaw_rate_ref_radps(0.2, CALM))
    rig.track = (True, 0.0, -0.55)
    out = rig.step()
    assert rig.mc.phase == P.GRASP and out.latch == [(1, m.LatchAction.CLOSE)]
    rig.latch[1] = m.LatchState.CLOSED
    for _ in range(5):
        rig.step()
        assert rig.mc.phase == P.GRASP  # closed but not charging yet: not docked
    rig.charging[1] = True
    out = rig.step()
    assert rig.mc.phase == P.IDLE and rig.mc.occupied == {1: "m1"}
    assert any(e.kind == m.DockingEventKind.DOCKED for e in out.events)
    assert (out.surge_mps, out.sway_mps, out.yaw_rate_radps) == (0.0, 0.0, 0.0)


def test_docked_names_the_amussel_the_dock_board_reports() -> None:
    rig = Rig()
    rig.board = {1: "m9"}  # type: ignore[attr-defined]  # another one floated in first
    rig.dock(1)
    rig.run_until(P.SEARCH)
    rig.track = (True, 0.0, -0.55)
    rig.step()
    rig.step()
    rig.latch[1] = m.LatchState.CLOSED
    rig.charging[1] = True
    out = rig.step()
    (ev,) = [e for e in out.events if e.kind == m.DockingEventKind.DOCKED]
    assert (ev.amussel_id, ev.dock_index) == ("m9", 1) and "asked for m1" in ev.message
    assert rig.mc.occupied == {1: "m9"}


def test_already_charging_dock_is_not_a_rising_edge() -> None:
    rig = Rig()
    rig.dock(2)
    rig.run_until(P.SEARCH)
    rig.track = (True, 0.0, -0.6)
    rig.step()
    rig.step()
    assert rig.mc.phase == P.GRASP


def test_lost_target_returns_to_search() -> None:
    rig = Rig()
    rig.dock(0)
    rig.run_until(P.SEARCH)
    rig.track = (True, 0.1, 0.2)
    rig.step()
    assert rig.mc.phase == P.APPROACH
    rig.track = (False, 0.1, 0.2)
    out = rig.step()
    assert rig.mc.phase == P.SEARCH
    assert any(e.kind == m.DockingEventKind.TARGET_LOST for e in out.events)


def test_failed_grasp_backs_off_and_retries_then_gives_up() -> None:
    rig = Rig(max_retries=2, grasp_timeout_s=1.0, backoff_s=1.0)
    rig.dock(0)
    rig.run_until(P.SEARCH)
    kinds: list[m.DockingEventKind] = []
    for attempt in range(3):
        rig.track = (True, 0.0, -0.7)
        rig.run_until(P.GRASP)
        rig.latch[0] = m.LatchState.CLOSED  # closed, but the coils never couple
        out = rig.run_until(P.BACKOFF)
        assert (0, m.LatchAction.OPEN) in out.latch
        rig.latch[0] = m.LatchState.OPEN
        out = rig.step()
        assert out.surge_mps < 0  # reversing away from the dock
        nxt = rig.run_until(P.SEARCH if attempt < 2 else P.IDLE)
        kinds += [e.kind for e in nxt.events]
    assert m.DockingEventKind.ATTEMPT_FAILED in kinds
    assert rig.mc.attempt is None and rig.mc.occupied == {}


def test_stale_or_missing_inputs_stop_the_vehicle_and_resume_when_fresh() -> None:
    rig = Rig()
    rig.dock(0)
    rig.run_until(P.SEARCH)
    rig.track = (True, 0.3, 0.0)
    rig.step()
    rig.stale_track = True
    out = rig.step()
    assert rig.mc.phase == P.SAFE_STOP
    assert (out.surge_mps, out.sway_mps, out.yaw_rate_radps) == (0.0, 0.0, 0.0)
    assert "track" in out.reason
    for _ in range(20):
        out = rig.step()
        assert rig.mc.phase == P.SAFE_STOP and out.yaw_rate_radps == 0.0
    rig.stale_track = False
    rig.run_until(P.SEARCH, 3.0)  # resumes by re-acquiring
    rig.missing = ("fusion",)
    out = rig.step()
    assert rig.mc.phase == P.SAFE_STOP and "fusion" in out.reason


def test_a_state_machine_error_fails_safe() -> None:
    rig = Rig()
    rig.dock(0)
    rig.run_until(P.SEARCH)
    out = rig.mc.fail_safe(rig.t, "boom")
    assert rig.mc.phase == P.SAFE_STOP and out.surge_mps == 0.0 and out.yaw_rate_radps == 0.0


def test_commands_are_refused_with_reasons() -> None:
    rig = Rig()
    mc = rig.mc
    r = mc.command(m.DockingAction.UNDOCK, dock_index=2, amussel_id=None, now_s=0)
    assert not r.ok and r.code == m.ReplyCode.DOCK_EMPTY
    mc.occupied[3] = "m9"
    r = mc.command(m.DockingAction.DOCK, dock_index=3, amussel_id="m1", now_s=0)
    assert not r.ok and r.code == m.ReplyCode.DOCK_OCCUPIED
    assert (
        mc.command(m.DockingAction.DOCK, dock_index=0, amussel_id=None, now_s=0).code
        == m.ReplyCode.BAD_REQUEST
    )
    assert mc.command(m.DockingAction.DOCK, dock_index=0, amussel_id="m1", now_s=0).ok
    assert (
        mc.command(m.DockingAction.DOCK, dock_index=1, amussel_id="m2", now_s=0).code
        == m.ReplyCode.BUSY
    )
    assert mc.command(m.DockingAction.ABORT, dock_index=None, amussel_id=None, now_s=0).ok
    assert mc.phase == P.IDLE


def test_undock_opens_and_reverses_for_10_s() -> None:
    rig = Rig()
    rig.mc.occupied[2] = "m1"
    rig.latch[2] = m.LatchState.CLOSED
    t0 = rig.t
    assert rig.mc.command(m.DockingAction.UNDOCK, dock_index=2, amussel_id=None, now_s=rig.t).ok
    out = rig.step(0.1)  # the first cycle may come a whole period after the command
    assert (2, m.LatchAction.OPEN) in out.latch
    assert out.surge_mps == pytest.approx(0.25)  # dock 2 is astern: reversing away means forward
    opens = 1
    for _ in range(30):  # the board keeps saying closed: the open command is repeated
        opens += (2, m.LatchAction.OPEN) in rig.step(0.1).latch
    assert opens == 2
    rig.latch[2] = m.LatchState.OPEN
    rig.run_until(P.IDLE, 12.0)
    assert rig.t - t0 == pytest.approx(10.0, abs=0.15)
    assert rig.mc.occupied == {}


def test_undock_interrupted_by_safe_stops_still_ends_after_10_s_of_moving() -> None:
    rig = Rig()
    rig.mc.occupied[2] = "m1"
    rig.latch[2] = m.LatchState.OPEN
    assert rig.mc.command(m.DockingAction.UNDOCK, dock_index=2, amussel_id=None, now_s=rig.t).ok
    moving_s = 0.0
    for _ in range(3):  # stale inputs every 3 s of moving, each held for 2 s
        for _ in range(30):
            out = rig.step(0.1)
            moving_s += 0.1 if out.surge_mps != 0.0 else 0.0
        rig.missing = ("charger",)
        for _ in range(20):
            assert rig.step(0.1).surge_mps == 0.0
        assert rig.mc.phase == P.SAFE_STOP
        rig.missing = ()
    while rig.mc.phase != P.IDLE:
        assert moving_s < 10.5, "the undock restarted its 10 s after a resume"
        moving_s += 0.1 if rig.step(0.1).surge_mps != 0.0 else 0.0
    # resumes continue the phase's clock: 10 s of reversing in all, not 10 s after the last stop
    assert moving_s == pytest.approx(10.0, abs=0.5)  # one cycle per stop is the stale one
    assert rig.mc.occupied == {}


def test_condition_switch_has_hysteresis() -> None:
    sw = ConditionSwitch(window_s=2.0, high_radps=0.06, low_radps=0.035)
    t = 0.0
    for _ in range(30):  # calm water
        t += 0.1
        sw.add(t, 0.01, 0.01)
    assert sw.condition == m.WaterCondition.CALM
    changed = False
    for k in range(40):  # chop
        t += 0.1
        changed |= sw.add(t, 0.1 * math.sin(k), 0.1 * math.cos(k))
    assert changed and sw.condition == m.WaterCondition.TURBULENT
    for _ in range(25):  # in between: stays turbulent
        t += 0.1
        sw.add(t, 0.045, 0.0)
    assert sw.condition == m.WaterCondition.TURBULENT
    for _ in range(40):
        t += 0.1
        sw.add(t, 0.005, 0.005)
    assert sw.condition == m.WaterCondition.CALM


def test_machine_follows_the_condition_unless_forced() -> None:
    rig = Rig()
    inp = rig.inputs()
    rig.mc.step(Inputs(inp.now_ns, None, inp.charge, inp.pan, None, (), m.WaterCondition.TURBULENT))
    assert rig.mc.regulator() == TURBULENT
    forced = DockingMachine(MachineParams(condition="calm"))
    forced.step(Inputs(inp.now_ns, None, inp.charge, inp.pan, None, (), m.WaterCondition.TURBULENT))
    assert forced.regulator() == CALM


def pan_world(pan_error_rad: float) -> m.SimWorldState:
    """The twin's world with the pan on dock 1, ``pan_error_rad`` off its preset."""
    return m.SimWorldState(
        sender_id="t",
        capture_ns=0,
        publish_ns=0,
        apad_id="a",
        apad=m.BodyPose(north_m=0, east_m=0),
        pan_angle_rad=math.pi / 2 + pan_error_rad,
        pan_moving=False,
        pan_dock_index=1,
        amussels=[],
        wave_height_m=0.02,
        wave_period_s=2,
        sun_elevation_rad=0.6,
        seed=0,
        sim_time_ns=0,
    )


@pytest.mark.parametrize("pan_error_rad", [-0.05, -0.02, 0.0, 0.03, 0.06])
def test_sift_alignment_measures_the_pan_error(pan_error_rad: float) -> None:
    r = Renderer(seed=2)
    frame = r.render(pan_world(pan_error_rad)).raw
    found = DockAligner(r.template).measure(frame, m.Mounting.CW90)
    assert found is not None and found.matches >= 8
    assert found.offset_rad == pytest.approx(-pan_error_rad, abs=0.004)


def test_command_watchdog() -> None:
    wd = CommandWatchdog(timeout_s=0.5)
    assert wd.output(0)[0] == (0.0, 0.0, 0.0)
    wd.offer(
        m.VelocityCommand(**st(1.0), surge_mps=0.2, sway_mps=0.0, yaw_rate_radps=0.1), int(1.0 * S)
    )  # type: ignore[arg-type]
    assert wd.output(int(1.3 * S)) == ((0.2, 0.0, 0.1), "")
    refs, why = wd.output(int(1.6 * S))
    assert refs == (0.0, 0.0, 0.0) and "old" in why
    wd.offer(
        m.VelocityCommand(**st(0.5), surge_mps=0.9, sway_mps=0.0, yaw_rate_radps=0.0), int(1.6 * S)
    )  # type: ignore[arg-type]
    assert wd.latest is not None and wd.latest.surge_mps == 0.2  # an older command never wins


def test_a_future_stamped_command_never_takes_over() -> None:
    wd = CommandWatchdog(timeout_s=0.5, max_skew_s=0.25)
    honest = m.VelocityCommand(**st(10.0), surge_mps=0.1, sway_mps=0.0, yaw_rate_radps=0.0)  # type: ignore[arg-type]
    forged = m.VelocityCommand(**st(1000.0), surge_mps=1.5, sway_mps=0.0, yaw_rate_radps=0.0)  # type: ignore[arg-type]
    assert wd.offer(honest, int(10.0 * S)) == ""
    why = wd.offer(forged, int(10.1 * S))
    assert "989.90 s in the future" in why and wd.refused == 1
    assert wd.output(int(10.2 * S)) == ((0.1, 0.0, 0.0), "")  # the honest one still rules
    later = m.VelocityCommand(**st(10.3), surge_mps=0.0, sway_mps=0.0, yaw_rate_radps=0.0)  # type: ignore[arg-type]
    assert wd.offer(later, int(10.3 * S)) == ""
    assert wd.output(int(10.4 * S))[0] == (0.0, 0.0, 0.0)
    # the swarm clock jumps back under a held command: zero, not a command from the future
    refs, why = wd.output(int(5.0 * S))
    assert refs == (0.0, 0.0, 0.0) and "future" in why


def test_goto_drives_to_the_point_and_stops_on_stale_gps() -> None:
    """A kinematic aPad driven by the machine's own references reaches the goal."""
    mc = DockingMachine()
    assert not mc.command(m.DockingAction.GOTO, dock_index=None, amussel_id=None, now_s=0).ok
    assert mc.command(
        m.DockingAction.GOTO, dock_index=None, amussel_id=None, now_s=10.0, target=(5.0, -3.0, 0.5)
    ).ok
    north, east, yaw, t = 0.0, 0.0, 2.0, 10.0  # facing away from the goal
    arrived = False
    for _ in range(1500):
        t += 0.1
        s = st(t)
        gps = m.GpsFix(**s, north_m=north, east_m=east, std_m=0.02, rtk=True)  # type: ignore[arg-type]
        imu = imu_at(t, yaw_rad=yaw)
        pan = m.PanState(**s, angle_rad=0.0, target_angle_rad=0.0, dock_index=0, moving=False)  # type: ignore[arg-type]
        out = mc.step(Inputs(int(t * S), None, {}, pan, None, (), gps=gps, imu=imu))
        if any(e.kind == m.DockingEventKind.ARRIVED for e in out.events):
            arrived = True
            break
        yaw += out.yaw_rate_radps * 0.1
        north += out.surge_mps * math.cos(yaw) * 0.1
        east += out.surge_mps * math.sin(yaw) * 0.1
    assert arrived and mc.phase == P.IDLE
    assert math.hypot(north - 5.0, east + 3.0) <= 0.5
    mc.command(
        m.DockingAction.GOTO, dock_index=None, amussel_id=None, now_s=t, target=(0.0, 0.0, 0.5)
    )
    s = st(t + 5.0)  # GPS last heard 5 s ago
    pan = m.PanState(**s, angle_rad=0.0, target_angle_rad=0.0, dock_index=0, moving=False)  # type: ignore[arg-type]
    out = mc.step(Inputs(int((t + 5.0) * S), None, {}, pan, None, (), gps=gps, imu=imu))
    assert mc.phase == P.SAFE_STOP and out.surge_mps == 0.0 and "GPS" in out.reason


def test_grasp_keeps_closing_in_until_the_latch_shuts() -> None:
    rig = Rig()
    rig.dock(1)
    rig.run_until(P.SEARCH)
    rig.track = (True, 0.1, -0.6)
    rig.step()
    assert rig.mc.phase == P.GRASP
    out = rig.step()
    assert out.sway_mps == pytest.approx(surge_ref_mps(0.1, CALM))  # dock 1: starboard
    assert out.yaw_rate_radps == pytest.approx(yaw_rate_ref_radps(0.1, CALM))
    rig.latch[1] = m.LatchState.CLOSED
    out = rig.step()
    assert (out.surge_mps, out.sway_mps, out.yaw_rate_radps) == (0.0, 0.0, 0.0)


def test_align_gate_measures_only_a_settled_pan_for_a_while_after_each_command() -> None:
    from swarmdock.services.align.gate import MeasureGate

    g = MeasureGate(rate_hz=5.0, window_s=4.0)
    ms = 1_000_000
    assert not g.admit(0, pan_moving=False, dock_index=0)  # no pan state yet
    g.pan(0, dock_index=0, target_rad=0.0, moving=False)
    assert g.admit(100 * ms, pan_moving=False, dock_index=0)
    assert not g.admit(150 * ms, pan_moving=False, dock_index=0)  # at most 5 Hz
    assert not g.admit(400 * ms, pan_moving=False, dock_index=1)  # another dock's frame
    assert not g.admit(400 * ms, pan_moving=True, dock_index=0)
    assert not g.admit(4500 * ms, pan_moving=False, dock_index=0)  # window over
    # the same target commanded again (docking asks for the preset the pan holds): new window
    g.pan(5000 * ms, dock_index=0, target_rad=0.0, moving=False, commands=1)
    assert not g.admit(4900 * ms, pan_moving=False, dock_index=0)  # taken before the command
    assert g.admit(5100 * ms, pan_moving=False, dock_index=0)
    g.pan(6000 * ms, dock_index=1, target_rad=1.57, moving=True, commands=2)
    assert not g.admit(6100 * ms, pan_moving=False, dock_index=1)  # still moving
    g.pan(7000 * ms, dock_index=1, target_rad=1.57, moving=False, commands=2)
    assert g.admit(7100 * ms, pan_moving=False, dock_index=1)
    g.docking(False)  # docking left its pan phase: no SIFT, window or not
    assert not g.admit(7400 * ms, pan_moving=False, dock_index=1)
    g.docking(None)  # a docking state that does not say: the window alone decides
    assert g.admit(7700 * ms, pan_moving=False, dock_index=1)
    g.docking(True)
    assert g.admit(8000 * ms, pan_moving=False, dock_index=1)


def test_the_align_service_measures_only_while_docking_takes_the_alignment(
    router: str, make_bus: Any, run_service: Any
) -> None:
    from swarmdock.runtime.frames import encode_jpeg
    from swarmdock.services.align.config import AlignSettings
    from swarmdock.services.align.main import main as align_main

    svc = run_service("align", client_settings(AlignSettings, router), align_main)
    rt = svc.rt
    bus = make_bus()
    out = bus.subscribe(m.PanAlignment, rt.keys.pan_alignment(), latest_only=False)
    pan_pub = bus.publisher(rt.keys.pan_state(), latest_only=False)
    state_pub = bus.publisher(rt.keys.docking_state(), latest_only=True)
    frame_pub = bus.publisher(rt.keys.frame("rgb"), latest_only=True)
    raw = Renderer(seed=2).render(pan_world(0.03)).raw
    jpeg = encode_jpeg(raw)
    frame_key = rt.keys.frame("rgb")
    ms = 1_000_000
    got: list[m.PanAlignment] = []

    def frame(seq: int) -> None:
        """Frame ``seq`` (captured at seq x 300 ms), once the service has taken it (put again
        only until its subscription is up: a frame put twice could be measured late)."""
        seen = rt.bus.counters.received[frame_key]
        header = frame_header(
            capture_ns=seq * 300 * ms, publish_ns=seq * 300 * ms, seq=seq, dock_index=1
        )
        header = header.model_copy(update={"height_px": raw.shape[0], "width_px": raw.shape[1]})
        frame_pub.put_frame(header, jpeg)
        while seq == 1 and not wait_for(lambda: rt.bus.counters.received[frame_key] > seen, 0.5):
            frame_pub.put_frame(header, jpeg)
        assert wait_for(lambda: rt.bus.counters.received[frame_key] > seen, 10)

    def says(aligning: bool | None) -> None:
        state = m.DockingState(
            sender_id="apad1/docking", capture_ns=1, publish_ns=1, phase="pan", aligning=aligning
        )  # type: ignore[arg-type]
        assert wait_for(
            lambda: state_pub.put(state) or rt.detail.get("docking_aligning", "-") == aligning, 10
        )

    def alignment_of(seq: int) -> m.PanAlignment:
        assert wait_for(
            lambda: (
                bool(got.extend(a.message for a in out.take()))
                or any(a.capture_ns == seq * 300 * ms for a in got)
            ),
            10,
        )
        return next(a for a in got if a.capture_ns == seq * 300 * ms)

    rest = m.PanState(
        sender_id="apad1/camera",
        capture_ns=1,
        publish_ns=1,
        angle_rad=math.pi / 2 + 0.03,
        target_angle_rad=math.pi / 2,
        dock_index=1,
        moving=False,
    )  # type: ignore[arg-type]
    assert wait_for(lambda: pan_pub.put(rest) or rt.bus.counters.received[rt.keys.pan_state()] > 0)
    frame(1)  # no docking state heard: the window alone decides
    a = alignment_of(1)
    assert a.found and a.offset_rad == pytest.approx(-0.03, abs=0.004)
    says(False)  # docking left its pan phase
    for seq in (2, 3, 4):
        frame(seq)
    says(True)
    frame(5)
    assert alignment_of(5).found
    # the frames taken while docking did not want it were never measured (the service works
    # through its frames in order: a measurement of one would have come before frame 5's)
    assert [x.capture_ns // (300 * ms) for x in got] == [1, 5]


def test_the_watchdog_zeroes_at_once_when_the_commander_goes() -> None:
    wd = CommandWatchdog(timeout_s=0.5)
    wd.offer(
        m.VelocityCommand(**st(1.0), surge_mps=0.3, sway_mps=0.0, yaw_rate_radps=0.0), int(1.0 * S)
    )  # type: ignore[arg-type]
    assert wd.output(int(1.1 * S))[0] == (0.3, 0.0, 0.0)
    wd.commander_gone = "docking service gone"
    assert wd.output(int(1.2 * S)) == ((0.0, 0.0, 0.0), "docking service gone")  # not at 1.5 s


def test_a_restart_keeps_the_docks_and_ends_the_attempt_with_a_reason(tmp_path: Path) -> None:
    from swarmdock.services.docking.store import StateStore, StoreError

    rig = Rig()
    rig.mc.occupied[1] = "m7"
    rig.mc.pan_offset_rad[1] = 0.02
    rig.dock(0)
    rig.run_until(P.SEARCH)
    store = StateStore(tmp_path / "state" / "docking.sqlite")
    assert store.save(rig.mc.snapshot(), 1)
    assert not store.save(rig.mc.snapshot(), 2)  # unchanged: not written again
    store.close()
    # a new process: a new machine reads the file
    again = DockingMachine(MachineParams())
    snap = StateStore(tmp_path / "state" / "docking.sqlite").load()
    assert snap is not None
    why = again.restore(snap, 50.0)
    assert again.occupied == {1: "m7"} and again.pan_offset_rad[1] == 0.02
    assert again.phase == P.IDLE and "restarted during search (docking m1 at dock 0)" in why
    out = again.step(rig.inputs())
    assert any(e.kind == m.DockingEventKind.ATTEMPT_FAILED for e in out.events)
    r = again.command(m.DockingAction.DOCK, dock_index=2, amussel_id="m7", now_s=51.0)
    assert not r.ok and "already docked at dock 1" in r.message  # one aMussel, one dock
    (tmp_path / "bad.sqlite").write_bytes(b"not a database at all" * 100)
    with pytest.raises(StoreError, match=r"bad\.sqlite"):
        StateStore(tmp_path / "bad.sqlite").load()


class PlacedRig(Rig):
    """A rig that knows where it is: the aPad at the origin heading north, the camera on the
    attempt's dock, and where the aMussel asked for last reported itself."""

    def __init__(self, **params: object) -> None:
        super().__init__(**params)
        self.fix: tuple[float, float] | None = None
        self.fix_age_s = 0.0

    def inputs(self) -> Inputs:
        inp = super().inputs()
        s = st(self.t)
        dock = self.mc.attempt.dock_index if self.mc.attempt else 0
        assert inp.pan is not None
        return dataclasses.replace(
            inp,
            pan=inp.pan.model_copy(update={"angle_rad": dock_bearing_rad(dock)}),
            gps=m.GpsFix(**s, north_m=0.0, east_m=0.0, std_m=0.5),  # type: ignore[arg-type]
            imu=imu_at(self.t, yaw_rad=0.0),
            target_fix=None
            if self.fix is None
            else (*self.fix, int((self.t - self.fix_age_s) * S)),
        )


def test_the_search_passes_over_a_target_where_the_amussel_asked_for_cannot_be() -> None:
    rig = PlacedRig()
    rig.fix = (-6.0, 0.0)  # the aMussel asked for is south; the camera on dock 1 looks east
    rig.dock(1)
    rig.run_until(P.SEARCH)
    rig.track = (True, 0.1, 0.3)  # another aMussel, straight ahead of the camera
    events = [e for _ in range(20) for e in rig.step().events]
    assert rig.mc.phase == P.SEARCH
    rejected = [e for e in events if e.kind == m.DockingEventKind.TARGET_REJECTED]
    assert len(rejected) == 1 and "-8" in rejected[0].message  # -86 deg, said once
    out = rig.step()
    assert out.yaw_rate_radps == pytest.approx(CALM.r_search_radps)  # still turning
    # the one asked for comes into view: east of the aPad, a little to the camera's right
    rig.fix = (-1.0, 6.0)
    rig.track = (True, 0.35, 0.3)
    rig.step()
    assert rig.mc.phase == P.APPROACH


@pytest.mark.parametrize(
    ("params", "fix", "age_s"),
    [
        ({"target_bearing_gate_rad": 0.0}, (-6.0, 0.0), 0.0),  # the check turned off
        ({}, (-6.0, 0.0), 30.0),  # a position too old to judge by
        ({}, (-1.0, 0.0), 0.0),  # too near for GPS to tell a bearing
        ({}, None, 0.0),  # the aMussel never said where it is
    ],
)
def test_the_bearing_check_stands_aside_when_it_cannot_judge(
    params: dict[str, float], fix: tuple[float, float] | None, age_s: float
) -> None:
    rig = PlacedRig(**params)
    rig.fix, rig.fix_age_s = fix, age_s
    rig.dock(1)
    rig.run_until(P.SEARCH)
    rig.track = (True, 0.1, 0.3)
    rig.step()
    assert rig.mc.phase == P.APPROACH


@pytest.mark.parametrize(("yaw", "rel"), [(0.0, 0.0), (0.3, 0.12), (-1.2, -0.15)])
def test_the_bearing_check_reads_a_rendered_cap_where_its_position_puts_it(
    yaw: float, rel: float
) -> None:
    """Sign and scale, checked on the camera twin and the real hue detector: a cap rendered
    at a relative bearing is found at the ex the check turns back into that bearing."""
    north, east = 5.0 * math.cos(yaw + rel), 5.0 * math.sin(yaw + rel)
    found = HueDetector().detect(
        Renderer(seed=4).render(scene([(north, east)], yaw=yaw)).raw, m.Mounting.CW90
    )
    assert found is not None and (found.ex_norm > 0.1) == (rel > 0.1)
    mc = DockingMachine()
    s = st(1.0)
    inp = Inputs(
        int(1.0 * S),
        m.Track(**s, valid=True, ex_norm=found.ex_norm, ey_norm=found.ey_norm),  # type: ignore[arg-type]
        pan=m.PanState(**s, angle_rad=0.0, target_angle_rad=0.0, dock_index=0, moving=False),  # type: ignore[arg-type]
        gps=m.GpsFix(**s, north_m=0.0, east_m=0.0, std_m=0.0),  # type: ignore[arg-type]
        imu=imu_at(1.0, yaw_rad=yaw),
        target_fix=(north, east, int(1.0 * S)),
    )
    judged = mc.bearing_mismatch_rad(inp)
    assert judged is not None and abs(judged[0]) < 0.03, judged


@pytest.mark.parametrize(("fix", "turn"), [((6.0, 1.0), -1.0), ((-6.0, 1.0), 1.0), (None, 1.0)])
def test_the_search_turns_the_shorter_way_to_where_the_amussel_says_it_is(
    fix: tuple[float, float] | None, turn: float
) -> None:
    rig = PlacedRig()
    rig.fix = fix  # north of the aPad: anticlockwise from the camera on dock 1 (east)
    rig.dock(1)
    rig.run_until(P.SEARCH)
    out = rig.step()
    assert out.yaw_rate_radps == pytest.approx(turn * CALM.r_search_radps)
    rig.fix = None if fix is None else (-fix[0], fix[1])  # it moved: the search keeps its way
    assert rig.step().yaw_rate_radps == pytest.approx(turn * CALM.r_search_radps)
    rig.track = (True, 0.0, 0.3)
    rig.fix = None if fix is None else (0.0, 6.0)
    rig.step()
    assert rig.mc.phase == P.APPROACH
    # lost during the approach: the new search chooses again, from where it is now
    rig.fix = None if fix is None else (fix[0], 1.0)
    rig.track = (False, 0.0, 0.0)
    out = rig.step()
    assert rig.mc.phase == P.SEARCH
    assert out.yaw_rate_radps == pytest.approx(turn * CALM.r_search_radps)


def test_a_new_search_says_again_what_it_passes_over() -> None:
    rig = PlacedRig()
    rig.fix = (-6.0, 0.0)  # south; the camera on dock 1 looks east at another target
    rig.track = (True, 0.1, 0.3)
    said = []
    for _ in range(2):  # the same wrong target, in two searches of two attempts
        rig.dock(1)
        out = rig.run_until(P.SEARCH)
        events = out.events + [e for _ in range(5) for e in rig.step().events]
        said.append(sum(e.kind == m.DockingEventKind.TARGET_REJECTED for e in events))
        assert rig.mc.command(
            m.DockingAction.ABORT, dock_index=None, amussel_id=None, now_s=rig.t
        ).ok
    assert said == [1, 1]
