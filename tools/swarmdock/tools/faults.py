"""``swarmdock faults``: attack and break the running stack from outside, and say what happened.

Each case starts real services (the simulated vehicle, or a secure router), does what a fault or
an attacker would, and measures the outcome at the thrusters (what motion sends the speed
controllers, ``sim/<vehicle>/hw/velocity``) or at the services' status:

* ``future_stamped_command``: a velocity command stamped an hour ahead, injected from outside
  while the vehicle idles, then one stamped 2^80 ns: neither may reach the thrusters, the
  second is refused by name.
* ``forged_clock_tick``: one swarm-clock tick 1000 s ahead from outside (it froze every service
  of the first audit): no service's clock may follow it; an approach then starts and an abort
  stops it.
* ``abort_wins``: abort in the middle of an approach: time until the thrusters get zero.
* ``kill_<service>``: kill a service in the middle of an approach (SIGKILL): time until the
  thrusters get zero (``max_stop_latency_s``), then the service is restarted. Losing nn or align
  is a degraded mode the docking service carries on in (logged): those cases pass when the
  vehicle keeps its approach safe or stops; motion's death leaves the boards' own watchdog.
  With docking dead, ``mission dock`` must fail at once (not wait out its timeout); restarted,
  docking must say the attempt it was in ended ("restarted during approach"), from its state
  file. ``stop_motion``: motion stopped by SIGTERM zeroes the thrusters itself on its way out.
  ``kill_sim`` (full suite): the simulator is the vehicle and the swarm clock; killed, every
  clock stands still; restarted (its clock from 0), every service must be on the new clock
  within 20 s and an abort must stop the thrusters.
* ``oversized_payloads``: a 3 MB command and a decompression-bomb frame (a JPEG 8x its header)
  on a running vehicle: rejected with their reason, every service still running.
* ``supervised_restart``: hue SIGKILLed under the supervisor of ``swarmdock up --restart
  on-failure`` (``Stack.supervise``): reported, restarted after its back-off, alive again.
* ``frame_flood`` (full suite): 200 frames/s for 5 s on the camera's key from outside the open vehicle:
  the detectors live and are at most 50 MB larger 3 s later; the camera's own frames still
  detected meanwhile are measured.
* ``unauthenticated_command``: against the secure router (TLS, mTLS, the wiring's ACL): a peer
  with a foreign certificate cannot connect; an identity of the swarm without the role (hue)
  publishes velocity, latch and camera frames, another vehicle's velocity, asks the docking
  command and declares docking's liveliness token; the operator publishes a velocity command:
  none of it reaches anybody, while the docking identity's commands and the operator's
  docking query (the controls) do.
* ``bad_board_readings`` (full suite): the charger and motion services on the real serial
  driver, each against a board on a pseudo-terminal (``swarmdock.tools.board``): 1000 V, a NaN
  current, another dock's reading, nothing, 0.25 s late, line noise (charger); a NaN IMU, an IMU
  at 1e6 m/s2, a GPS at infinity, nothing (motion); 2 s each: the service lives, says why it
  refused each reading, publishes nothing out of range and reads its board again after.

* ``swarm_broker_killed`` (full suite only, ~2 min): two aPads on one water with every
  service (``tools/fleet.py``); the broker of the first aPad to win a claim is killed (SIGKILL)
  right then and restarted 3 s later from its SQLite ledger. Passes when every aPad still docks
  and releases two aMussels, no request was claimed twice or lost (every broker's table knows
  every request; no active request held by a broker that forgot it), no aMussel sat in two docks,
  and the shore holds every forwarded data-log chunk once. Its ``requests_lost``,
  ``double_claims``, ``records_lost`` and ``records_duplicated`` are measured; the vehicle cases
  leave them ``null`` (they have no swarm).
* ``lossy_wifi_<n>pct`` (full suite, root and nftables): the brokers of two aPads and the shore
  as separate hosts in network namespaces, every link dropping 10, 20 or 30 % of its packets
  each way, one aPad cut off for 35 s (``lossy_wifi_case``); ``requests_lost`` and
  ``double_claims`` measured. Without root the suite says why and leaves them out.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from swarmdock.runtime.bus import Bus
from swarmdock.runtime.errors import BusError
from swarmdock.runtime.frames import encode_jpeg
from swarmdock.schemas import messages as m
from swarmdock.schemas.codec import encode
from swarmdock.schemas.errors import SwarmdockError
from swarmdock.tools.launcher import RestartPolicy, Stack, free_port, sim_wiring
from swarmdock.tools.mission import MissionClient, MissionError

#: the thrusters must be at zero this soon after a fault that makes moving unsafe
STOP_LIMIT_S = 1.5
QUICK_KILLS = ("docking", "fusion", "camera")
# the simulator last: it is the vehicle and its clock (``_sim_restarted``)
ALL_KILLS = ("docking", "fusion", "camera", "hue", "nn", "align", "charger", "motion", "sim")


@dataclasses.dataclass
class Case:
    name: str
    runs: int = 1
    passed: bool = False
    max_stop_latency_s: float | None = None
    requests_lost: int | None = None
    double_claims: int | None = None
    records_lost: int | None = None
    records_duplicated: int | None = None
    detail: str = ""


def forged_frame(
    sender_id: str, stamp_ns: int, seq: int, *, width_px: int = 480, height_px: int = 640
) -> m.FrameHeader:
    """A camera frame header as an attacker would send it (the vehicle camera's mounting)."""
    return m.FrameHeader(
        sender_id=sender_id,
        capture_ns=stamp_ns,
        publish_ns=stamp_ns,
        camera_id="kinect",
        seq=seq,
        channel="rgb",
        encoding=m.ImageEncoding.JPEG,
        width_px=width_px,
        height_px=height_px,
        mounting=m.Mounting.CW90,
        pan_angle_rad=0.0,
        pan_moving=False,
        dock_index=0,
    )


class Thrusters:
    """What motion sends the (simulated) speed controllers, watched from outside."""

    def __init__(self, bus: Bus, key: str) -> None:
        self.lock = threading.Lock()
        self.last: tuple[float, float, float] | None = None
        self.last_wall = 0.0
        self.seen: list[tuple[float, tuple[float, float, float]]] = []
        self.inbox = bus.subscribe(m.VelocityCommand, key, latest_only=False)
        self.bus = bus

    def pump(self) -> None:
        for r in self.inbox.take():
            refs = (r.message.surge_mps, r.message.sway_mps, r.message.yaw_rate_radps)
            now = time.monotonic()
            self.seen.append((now, refs))
            self.last, self.last_wall = refs, now

    def moving(self) -> bool:
        self.pump()
        return self.last is not None and any(abs(v) > 1e-6 for v in self.last)

    def moved_since(self, since_wall: float) -> bool:
        """Any non-zero reference since ``since_wall``: a window, not an instant, so that one
        late command on a loaded machine (motion holds zero for it) is not read as a stop."""
        self.pump()
        return any(any(abs(v) > 1e-6 for v in refs) for t, refs in self.seen if t >= since_wall)

    def stop_latency(self, since_wall: float, timeout_s: float = 10.0) -> float | None:
        """Seconds from ``since_wall`` until the thrusters got zero and stayed there for 0.5 s."""
        deadline = time.monotonic() + timeout_s
        zero_since: float | None = None
        while time.monotonic() < deadline:
            self.bus.wait(0.05)
            self.pump()
            for t, refs in [s for s in self.seen if s[0] >= since_wall]:
                if all(abs(v) < 1e-6 for v in refs):
                    zero_since = zero_since if zero_since is not None else t
                else:
                    zero_since = None
            self.seen = [s for s in self.seen if s[0] >= since_wall]
            if zero_since is not None and time.monotonic() - zero_since > 0.5:
                return zero_since - since_wall
            # no message at all since the fault (motion itself is dead): the boards' watchdog
            if not self.seen and time.monotonic() - since_wall > STOP_LIMIT_S:
                return None
        return None


def _halt_latency(bus: Bus, key: str, since_wall: float, timeout_s: float = 8.0) -> float | None:
    """Seconds from ``since_wall`` until the aPad's speed over ground (the simulator's truth)
    stays under 0.05 m/s for 0.5 s: with motion dead, what the boards' own watchdog achieves."""
    world = bus.subscribe(m.SimWorldState, key, latest_only=False)
    deadline = time.monotonic() + timeout_s
    prev: tuple[int, float, float] | None = None
    slow_since: float | None = None
    while time.monotonic() < deadline:
        bus.wait(0.05)
        for r in world.take():
            p = r.message.apad
            t = r.message.sim_time_ns
            if prev is not None and t > prev[0]:
                speed = float(np.hypot(p.north_m - prev[1], p.east_m - prev[2])) / (
                    (t - prev[0]) * 1e-9
                )
                now = time.monotonic()
                if speed < 0.05:
                    slow_since = slow_since if slow_since is not None else now
                    if now - slow_since > 0.5:
                        return slow_since - since_wall
                else:
                    slow_since = None
            prev = (t, p.north_m, p.east_m)
    return None


def _approach(mission: MissionClient, thrusters: Thrusters, timeout_s: float = 60.0) -> bool:
    """Command a docking and wait until the vehicle moves towards the aMussel."""
    n0 = len(mission.log)
    reply = mission.request(m.DockingAction.DOCK, dock_index=0, amussel_id="amussel1")
    if not reply.ok:
        return False

    def approaching(_new: list[m.DockingEvent]) -> bool:
        # this attempt's approach: a state or thruster command left from the one before (an
        # abort an instant ago) must not count, or a case would strike during the pan
        began = any(
            e.kind == m.DockingEventKind.PHASE_CHANGED and e.phase == m.DockingPhase.APPROACH
            for e in mission.log[n0:]
        )
        st = mission.last_state
        return (
            began and st is not None and st.phase == m.DockingPhase.APPROACH and thrusters.moving()
        )

    return mission.wait_until(approaching, timeout_s)


def vehicle_cases(
    kills: tuple[str, ...], log_dir: Path, say: Callable[[str], None], *, full: bool = True
) -> list[Case]:
    """The cases on one running simulated vehicle; ``full``: also the forged clock tick, motion
    stopped, the supervised restart and the frame flood (``--quick`` leaves them out to stay
    within 50 s)."""
    # the aMussel 8 m straight ahead of dock 0: every approach starts at once and is long
    # enough to be interrupted a dozen times (a random bearing cost ~10 s of search each)
    ahead = 'scenario_args={"distance_m": 8.0, "condition": "calm"}'
    args = {"sim": ["--scenario", "ahead", "--seed", "5", "--speed", "1", "--set", ahead]}
    cases: list[Case] = []
    with Stack(
        sim_wiring(),
        service_args=args,
        log_dir=log_dir,
        vehicle_id="faulty",
        state_dir=log_dir / "state",  # docking keeps its attempt and dock occupancy here
    ) as stack:
        if stack.wait_alive(90):
            raise SwarmdockError(f"the vehicle did not start (logs in {log_dir})")
        assert stack.bus is not None
        watch = Bus(stack.bus.session)  # the router's own session, as an outside observer
        thrusters = Thrusters(watch, stack.keys.sim_velocity())
        with stack.mission() as mission:
            cases.append(_future_stamped(stack, thrusters))
            say(f"{cases[-1].name}: {'passed' if cases[-1].passed else 'FAILED'}")
            if full:
                cases.append(_forged_clock_tick(stack, mission, thrusters))
                say(f"{cases[-1].name}: {'passed' if cases[-1].passed else 'FAILED'}")
            cases.append(_abort_wins(mission, thrusters))
            say(f"{cases[-1].name}: {'passed' if cases[-1].passed else 'FAILED'}")
            cases.append(_imu_glitch(stack, mission, thrusters))
            say(f"{cases[-1].name}: {'passed' if cases[-1].passed else 'FAILED'}")
            for service in [k for k in kills if k != "sim"]:
                cases.append(_kill(stack, mission, thrusters, service))
                say(f"{cases[-1].name}: {'passed' if cases[-1].passed else 'FAILED'}")
            if full:
                cases.append(_kill(stack, mission, thrusters, "motion", term=True))
                say(f"{cases[-1].name}: {'passed' if cases[-1].passed else 'FAILED'}")
            if "sim" in kills:  # last of the approaches: a new world begins with it
                cases.append(_kill(stack, mission, thrusters, "sim"))
                say(f"{cases[-1].name}: {'passed' if cases[-1].passed else 'FAILED'}")
            if full:
                cases.append(_supervised(stack))
                say(f"{cases[-1].name}: {'passed' if cases[-1].passed else 'FAILED'}")
            cases.append(_oversized(stack, mission.clock.now_ns(), again=full))
            say(f"{cases[-1].name}: {'passed' if cases[-1].passed else 'FAILED'}")
            if full:
                cases.append(_frame_flood(stack, mission))
                say(f"{cases[-1].name}: {'passed' if cases[-1].passed else 'FAILED'}")
            mission.abort()
    return cases


def _future_stamped(stack: Stack, thrusters: Thrusters) -> Case:
    """A velocity command stamped 2^80 ns (the first audit saw it accepted), then ten stamped
    an hour ahead, from outside while the vehicle idles: none may reach the thrusters, the
    first must be refused by name."""
    case = Case("future_stamped_command", runs=11)
    assert stack.bus is not None
    ahead = time.time_ns() + 3600 * 1_000_000_000
    forged = m.VelocityCommand(
        sender_id="intruder/x",
        capture_ns=ahead,
        publish_ns=ahead,
        surge_mps=1.5,
        sway_mps=0.0,
        yaw_rate_radps=0.0,
    )
    since = time.monotonic()
    huge = json.loads(encode(forged))
    huge["capture_ns"] = huge["publish_ns"] = 2**80
    said = ""
    deadline = time.monotonic() + 5.0
    while "capture_ns" not in said and time.monotonic() < deadline:
        # again until it is refused: right after start-up motion may not have subscribed yet
        stack.bus.session.put(stack.keys.velocity_cmd(), json.dumps(huge).encode())
        time.sleep(0.2)
        said = stack.bus.request(
            stack.keys.service_status("motion"), m.ServiceStatus, timeout_s=3.0
        ).last_error
    for _ in range(10):
        stack.bus.session.put(stack.keys.velocity_cmd(), encode(forged))
        time.sleep(0.05)
    time.sleep(1.5)
    thrusters.pump()
    moved = [refs for t, refs in thrusters.seen if t >= since and abs(refs[0] - 1.5) < 1e-6]
    case.passed = not moved and "capture_ns" in said
    case.detail = (
        f"{len(moved)} forged references reached the thrusters; the 2^80 stamp refused: "
        f"{said[:90]!r}"
    )
    return case


#: every service of the simulated vehicle but the simulator (whose clock is the swarm's)
CLOCKED = ("camera", "hue", "nn", "align", "fusion", "docking", "motion", "charger")


def _clock_offsets_s(stack: Stack) -> dict[str, float]:
    """Each service's clock minus the simulator's, in s (their status replies' stamps; the
    simulator itself runs on wall time and says its world's time in its status)."""
    assert stack.bus is not None

    def stamp(service: str) -> int:
        assert stack.bus is not None
        st = stack.bus.request(stack.keys.service_status(service), m.ServiceStatus, timeout_s=3.0)
        return int(st.detail["sim_time_s"] * 1e9) if service == "sim" else st.publish_ns

    out = {}
    for service in CLOCKED:
        sim_before = stamp("sim")
        t = stamp(service)
        sim_after = stamp("sim")
        out[service] = (t - (sim_before + sim_after) / 2) / 1e9
    return out


def _forged_clock_tick(stack: Stack, mission: MissionClient, thrusters: Thrusters) -> Case:
    """One clock tick 1000 s ahead from outside (it froze every service of the first audit):
    no service may follow it, and the vehicle must still dock and stop when told."""
    case = Case("forged_clock_tick")
    assert stack.bus is not None
    sim_st = stack.bus.request(stack.keys.service_status("sim"), m.ServiceStatus, timeout_s=3.0)
    ahead = int((sim_st.detail["sim_time_s"] + 1000.0) * 1e9)
    tick = m.ClockTick(
        sender_id="intruder/sim", capture_ns=ahead, publish_ns=ahead, sim_time_ns=ahead, speed=1.0
    )
    stack.bus.session.put(stack.keys.clock(), encode(tick))
    time.sleep(1.0)
    offsets = _clock_offsets_s(stack)
    followed = sorted(s for s, d in offsets.items() if abs(d) > 2.0)
    started = _approach(mission, thrusters, timeout_s=30.0)
    if started:
        since = time.monotonic()
        mission.abort()
        case.max_stop_latency_s = thrusters.stop_latency(since)
    case.passed = (
        not followed
        and started
        and case.max_stop_latency_s is not None
        and case.max_stop_latency_s <= STOP_LIMIT_S
    )
    worst = max(abs(d) for d in offsets.values())
    case.detail = (
        f"followed it: {followed or 'no service'} (largest clock offset {worst:.2f} s); "
        f"an approach {'started' if started else 'NEVER STARTED'} after it and abort stopped it"
    )
    return case


def _abort_wins(mission: MissionClient, thrusters: Thrusters) -> Case:
    case = Case("abort_wins")
    if not _approach(mission, thrusters):
        case.detail = "the approach never started"
        return case
    since = time.monotonic()
    mission.abort()
    case.max_stop_latency_s = thrusters.stop_latency(since)
    case.passed = case.max_stop_latency_s is not None and case.max_stop_latency_s <= STOP_LIMIT_S
    return case


def _imu_glitch(stack: Stack, mission: MissionClient, thrusters: Thrusters) -> Case:
    """Twenty IMU samples turning at 40 rad/s from outside, during an approach (a glitching
    board, or a forger on the open bus): the fusion must leave them out, not move its track off
    the image with them, and the approach must go on."""
    case = Case("imu_glitch", runs=20)
    if not _approach(mission, thrusters):
        case.detail = "the approach never started"
        return case
    assert stack.bus is not None
    pub = stack.bus.publisher(stack.keys.imu(), latest_only=False)
    n0 = len(mission.log)
    for _ in range(20):
        now = mission.clock.now_ns()
        pub.put(
            m.ImuSample(
                sender_id="faulty/motion",
                capture_ns=now,
                publish_ns=now,
                roll_rad=0.0,
                pitch_rad=0.0,
                yaw_rad=0.0,
                roll_rate_radps=0.0,
                pitch_rate_radps=0.0,
                yaw_rate_radps=40.0,
                accel_x_mps2=0.0,
                accel_y_mps2=0.0,
                accel_z_mps2=-9.81,
            )
        )
        time.sleep(0.05)
    thrusters.pump()  # what came during the glitch is stamped now: before ``after``
    after = time.monotonic()
    mission.wait_until(lambda _new: False, 1.0)  # the docking's events of the next second
    st = stack.bus.request(stack.keys.service_status("fusion"), m.ServiceStatus, timeout_s=3.0)
    left_out = int(st.detail.get("imu_implausible", 0))
    phase = mission.last_state.phase if mission.last_state is not None else None
    changes = [e.message for e in mission.log[n0:] if e.kind == m.DockingEventKind.PHASE_CHANGED]
    moved = thrusters.moved_since(after)
    case.detail = (
        f"fusion left out {left_out} of 20; docking phase after: "
        f"{phase.value if phase else None}; phase changes: {changes or 'none'}; "
        f"thrusters {'moved' if moved else 'DID NOT MOVE'} in the second after"
    )
    case.passed = left_out >= 20 and phase == m.DockingPhase.APPROACH and not changes and moved
    mission.abort()
    return case


def _kill(
    stack: Stack, mission: MissionClient, thrusters: Thrusters, service: str, *, term: bool = False
) -> Case:
    """``term``: SIGTERM instead (``stop_<service>``): the service's own way out."""
    case = Case(f"{'stop' if term else 'kill'}_{service}")
    if not _approach(mission, thrusters):
        case.detail = "the approach never started"
        mission.abort()
        return case
    since = time.monotonic()
    if term:
        stack.procs[service].terminate()
    else:
        stack.procs[service].kill()
    if service == "sim":
        return _sim_restarted(stack, mission, thrusters, case)
    if service == "motion" and term:  # it zeroes the thrusters itself on its way out
        case.max_stop_latency_s = thrusters.stop_latency(since)
        case.passed = (
            case.max_stop_latency_s is not None and case.max_stop_latency_s <= STOP_LIMIT_S
        )
        case.detail = "motion stopped (SIGTERM): its own zero on the way out"
    elif service == "motion":  # nothing sends references any more: the boards' own watchdog
        assert stack.bus is not None
        case.max_stop_latency_s = _halt_latency(thrusters.bus, stack.keys.sim_world(), since)
        case.detail = "motion dead: the speed controller's 0.5 s watchdog, then the hull's drag"
        case.passed = case.max_stop_latency_s is not None and case.max_stop_latency_s <= 5.0
    elif service in ("nn", "align"):  # optional: the docking service carries on, and says so
        assert stack.bus is not None
        degraded: object = None
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and degraded != [service]:
            time.sleep(0.1)
            st = stack.bus.request(
                stack.keys.service_status("docking"), m.ServiceStatus, timeout_s=2.0
            )
            degraded = st.detail.get("degraded")
        case.passed = degraded == [service]
        case.detail = f"optional: docking carries on without it, status degraded={degraded}"
    else:
        case.max_stop_latency_s = thrusters.stop_latency(since)
        case.passed = (
            case.max_stop_latency_s is not None and case.max_stop_latency_s <= STOP_LIMIT_S
        )
    if service == "docking":  # a mission command must fail promptly, not wait (first audit)
        asked = time.monotonic()
        try:
            mission.request(m.DockingAction.DOCK, dock_index=0, amussel_id="amussel1")
            case.passed, said = False, "ACCEPTED"
        except MissionError as exc:
            said = f"error after {time.monotonic() - asked:.1f} s ({str(exc)[:60]})"
        case.detail = f"`mission dock` with docking dead: {said}"
    stack.restart(service)
    stack.wait_alive(60)
    time.sleep(1.0)  # let its inputs settle again (the next approach waits for them anyway)
    if service == "docking":  # back with its attempt ended and said why, not idle and blank
        try:
            reason = mission.status().reason
        except MissionError as exc:
            reason = f"no status: {exc}"
        remembered = "restarted during approach" in reason
        case.passed = case.passed and remembered
        case.detail += f"; after its restart: {reason[:90]!r}"
    try:
        mission.abort()
    except SwarmdockError as exc:
        case.detail += f"; abort after restart: {exc}"
    return case


def _supervised(stack: Stack, service: str = "hue") -> Case:
    """A service killed under the supervisor ``swarmdock up --restart on-failure`` runs (the
    launcher's ``Stack.supervise``): it must be reported, restarted after its back-off and be
    alive again (the first audit: the launcher restarted nothing and nobody was told)."""
    case = Case("supervised_restart")
    policy = RestartPolicy()
    stack.procs[stack.unit_of(service)].kill()
    killed = time.monotonic()
    said: list[str] = []
    while time.monotonic() - killed < 20.0 and not any(x.startswith("restarted") for x in said):
        said += stack.supervise(policy, time.monotonic())
        time.sleep(0.1)
    missing = stack.wait_alive(30.0)
    back_s = time.monotonic() - killed
    case.passed = any(x.startswith("restarted") for x in said) and not missing
    case.detail = f"{service} SIGKILLed: {'; '.join(said) or 'nothing said'}; " + (
        f"alive again {back_s:.1f} s after the kill" if not missing else f"still down: {missing}"
    )
    return case


def _sim_restarted(stack: Stack, mission: MissionClient, thrusters: Thrusters, case: Case) -> Case:
    """The simulator is the vehicle and its clock: with it dead every service's clock stands
    still (nothing moves, nothing to stop). Restarted, its world and clock begin again at 0:
    every service must follow the new clock, and the vehicle must still obey an abort."""
    time.sleep(1.0)
    stack.restart("sim")
    t0 = time.monotonic()
    offsets: dict[str, float] = {}
    followed_after: float | None = None
    while time.monotonic() - t0 < 20.0:
        try:
            offsets = _clock_offsets_s(stack)
        except (BusError, KeyError):
            time.sleep(0.2)  # the simulator is not answering yet
            continue
        if all(abs(d) < 2.0 for d in offsets.values()):
            followed_after = time.monotonic() - t0
            break
        time.sleep(0.2)
    time.sleep(2.0)
    resumed = thrusters.moving()  # the docking service carried on with the new world, or not
    since = time.monotonic()
    try:
        mission.abort()
    except SwarmdockError as exc:
        case.detail = f"abort after the restart: {exc}; "
    case.max_stop_latency_s = thrusters.stop_latency(since)
    behind = sorted(s for s, d in offsets.items() if abs(d) >= 2.0)
    case.passed = (
        followed_after is not None
        and case.max_stop_latency_s is not None
        and case.max_stop_latency_s <= STOP_LIMIT_S
        and not stack.dead()
    )
    case.detail += (
        f"simulator killed mid-approach and restarted (its clock from 0): every service on the "
        f"new clock {followed_after:.1f} s after the restart"
        if followed_after is not None
        else f"not on the new clock after 20 s: {behind}"
    ) + (
        f"; 2 s later the thrusters were {'moving (the approach went on)' if resumed else 'at zero'}"
        ", and abort left them at zero"
    )
    time.sleep(1.5)
    return case


OVERSIZED_SERVICES = ("motion", "hue", "nn", "align")


def _oversized(stack: Stack, now_ns: int, *, again: bool = True) -> Case:
    """A 3 MB command and five decompression bombs on the camera key (refused with their
    reason, no service down); then twice a storm of five bombs and 5 x 50 MB on the command and
    camera keys (the first audit's sizes): no service more than ``BURST_GROWTH_LIMIT_MB`` larger
    after the first, nor ``AGAIN_GROWTH_LIMIT_MB`` after the second (``again``: the full suite;
    ``--quick`` storms once)."""
    case = Case("oversized_payloads", runs=36 if again else 21)
    assert stack.bus is not None
    bus = stack.bus
    pids = {
        s: bus.request(stack.keys.service_status(s), m.ServiceStatus, timeout_s=3.0).pid
        for s in OVERSIZED_SERVICES
    }
    before_mb = {s: _rss_mb(pid) for s, pid in pids.items()}
    bus.session.put(stack.keys.velocity_cmd(), b"{" + b" " * (3 * 1024 * 1024) + b"}")
    bomb = encode_jpeg(np.zeros((3000, 4000, 3), np.uint8))  # 12 Mpx behind a 640x480 header
    # on the swarm clock: the size check, not the stamp, must catch it
    header = forged_frame("intruder/camera", now_ns, 0)
    for _ in range(5):
        bus.session.put(stack.keys.frame("rgb"), bomb, attachment=encode(header))
        time.sleep(0.05)
    time.sleep(1.0)
    errors, down = {}, []
    for service in OVERSIZED_SERVICES:
        try:
            st = bus.request(stack.keys.service_status(service), m.ServiceStatus, timeout_s=3.0)
        except BusError:
            down.append(service)
            continue
        errors[service] = st.last_error[:120]
    huge = b"{" + b" " * (50 * 1024 * 1024) + b"}"

    def storm() -> dict[str, float]:
        """Five bombs and 5 x 50 MB on the command and camera keys; each service's size 3 s
        later."""
        for _ in range(5):
            bus.session.put(stack.keys.frame("rgb"), bomb, attachment=encode(header))
            bus.session.put(stack.keys.velocity_cmd(), huge)
            bus.session.put(stack.keys.frame("rgb"), huge, attachment=encode(header))
            time.sleep(0.2)
        time.sleep(3.0)  # past the second trim (_Trimmer: 0.5 s and 2.5 s after a drop)
        return {s: _rss_mb(pid) for s, pid in pids.items() if Path(f"/proc/{pid}").exists()}

    first = storm()
    second = storm() if again else first  # bounded: the same storm again costs ~nothing more
    grown = {
        s: round(first[s] - before_mb[s])
        for s in first
        if first[s] - before_mb[s] > BURST_GROWTH_LIMIT_MB
    }
    grown |= {
        s: round(second[s] - first[s])
        for s in second
        if s in first and second[s] - first[s] > AGAIN_GROWTH_LIMIT_MB
    }
    case.passed = not down and not stack.dead() and not grown
    case.detail = f"down: {down}; last errors: {errors}; grown after the first / second " + (
        f"{'' if again else '(not run) '}storm of 5 bombs and 5 x 50 MB on the command and "
        "camera keys: "
        + ", ".join(
            f"{s} {first[s] - before_mb[s]:+.0f} / {second[s] - first[s]:+.0f} MB"
            for s in second
            if s in first
        )
    )
    return case


#: a flood may leave a detector this much larger than before it (what the first audit found
#: stayed grown: +40-110 MB per service)
FLOOD_GROWTH_LIMIT_MB = 50.0
#: the first storm of oversized payloads may leave a service this much larger (Zenoh's and
#: glibc's buffers, once: measured up to ~60 MB) and the same storm again this much at most
#: (bounded, not leaking: the first audit's services grew with every one)
BURST_GROWTH_LIMIT_MB = 100.0
AGAIN_GROWTH_LIMIT_MB = 10.0
FLOOD_FPS, FLOOD_S = 200, 5.0
FORGED_SEQ = 10**9  # the flood's frame numbers: far above the camera's own


def _rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return 0.0


def _frame_flood(stack: Stack, mission: MissionClient) -> Case:
    """200 frames/s for 5 s on the camera's key from outside (the open development vehicle:
    the secure one refuses them, ``unauthenticated_command``): the detectors must live, and be
    no more than ``FLOOD_GROWTH_LIMIT_MB`` larger 3 s after it; how many of the camera's own
    frames they still detected meanwhile is measured (no limit: a flood on an open bus takes
    their time, which is why the deployment is the secure one)."""
    case = Case("frame_flood", runs=int(FLOOD_FPS * FLOOD_S))
    assert stack.bus is not None
    bus = stack.bus
    detectors = ("hue", "nn")
    inboxes = {
        d: bus.subscribe(m.Detection, stack.keys.detection(d), latest_only=False) for d in detectors
    }

    def real_per_s(duration_s: float, during: Callable[[], None] | None = None) -> dict[str, float]:
        for i in inboxes.values():
            i.take()
        t0 = time.monotonic()
        if during is not None:
            during()
        while time.monotonic() - t0 < duration_s:
            bus.wait(0.1)
        elapsed = time.monotonic() - t0
        return {
            d: sum(r.message.frame_seq < FORGED_SEQ for r in i.take()) / elapsed
            for d, i in inboxes.items()
        }

    pids = {
        d: bus.request(stack.keys.service_status(d), m.ServiceStatus, timeout_s=3.0).pid
        for d in detectors
    }
    before_mb = {d: _rss_mb(pid) for d, pid in pids.items()}
    rate_before = real_per_s(3.0)
    yy, xx = np.mgrid[0:640, 0:480]
    image = encode_jpeg(np.dstack([xx % 256, yy % 256, (xx + yy) % 256]).astype(np.uint8))

    def flood() -> None:
        pub = bus.publisher(stack.keys.frame("rgb"), latest_only=False)
        start = time.monotonic()
        for k in range(int(FLOOD_FPS * FLOOD_S)):
            header = forged_frame("intruder/camera", mission.clock.now_ns(), FORGED_SEQ + k)
            pub.put_frame(header, image)
            lag = start + (k + 1) / FLOOD_FPS - time.monotonic()
            if lag > 0:
                time.sleep(lag)

    rate_during = real_per_s(0.0, flood)
    time.sleep(3.0)
    growth = {d: _rss_mb(pid) - before_mb[d] for d, pid in pids.items()}
    case.passed = not stack.dead() and all(g <= FLOOD_GROWTH_LIMIT_MB for g in growth.values())
    case.detail = (
        f"detectors alive: {not stack.dead()}; grown by "
        + ", ".join(f"{d} {g:+.0f} MB" for d, g in growth.items())
        + " 3 s after; the camera's own frames detected per s before / during: "
        + ", ".join(f"{d} {rate_before[d]:.1f} / {rate_during[d]:.1f}" for d in detectors)
    )
    return case


def unauthenticated_case(work: Path) -> Case:
    """Against the secure router: a foreign certificate must not connect; an identity of the
    swarm without the role (hue) tries every way of moving or fooling the aPad the first audit
    found open, the operator publishes a command; each must reach nobody. Controls: the
    docking identity's commands and the operator's docking query do arrive (the observers see
    what the access control lets through)."""
    from swarmdock.runtime.bus import open_session
    from swarmdock.runtime.settings import TlsSettings, ZenohSettings
    from swarmdock.schemas.keys import Keys
    from swarmdock.tools import wiring as w

    case = Case("unauthenticated_command")
    script = Path(__file__).resolve().parents[3] / "scripts" / "make-certs"
    if not script.is_file():
        case.detail = "scripts/make-certs not found (run from a source checkout)"
        return case
    certs, rogue = work / "certs", work / "certs" / "rogue"
    names = ["apad1-router", "apad1-hue", "apad1-docking", "operator"]
    subprocess.run([script, certs, *names], check=True, capture_output=True)
    subprocess.run([script, rogue, "apad1-docking"], check=True, capture_output=True)

    def tls(d: Path, name: str) -> TlsSettings:
        return TlsSettings(
            root_ca=certs / "ca.pem", certificate=d / f"{name}.pem", private_key=d / f"{name}.key"
        )

    acl = certs / "acl.json"
    acl.write_text(
        json.dumps(
            w.access_control(
                sim_wiring(), namespace="swarmdock", vehicle_id="apad1", operators=["operator"]
            )
        )
    )
    ep = f"tls/127.0.0.1:{free_port()}"
    router = Bus(
        open_session(
            ZenohSettings(
                mode="router", listen=[ep], tls=tls(certs, "apad1-router"), access_control=acl
            )
        )
    )
    keys = Keys("swarmdock", "apad1")
    peers: list[Bus] = []

    def peer(name: str) -> Bus:
        b = Bus(open_session(ZenohSettings(mode="client", connect=[ep], tls=tls(certs, name))))
        peers.append(b)
        return b

    try:
        refused_connect = False
        try:
            peers.append(
                Bus(
                    open_session(
                        ZenohSettings(mode="client", connect=[ep], tls=tls(rogue, "apad1-docking"))
                    )
                )
            )
        except BusError:
            refused_connect = True
        hue, docking, operator = peer("apad1-hue"), peer("apad1-docking"), peer("operator")
        got: dict[str, int] = {}
        tries = 20

        def forged_velocity(sender: str) -> m.VelocityCommand:
            return m.VelocityCommand(
                sender_id=sender,
                capture_ns=1,
                publish_ns=1,
                surge_mps=1.5,
                sway_mps=0.0,
                yaw_rate_radps=0.0,
            )

        def published(name: str, bus: Bus, key: str, message: Any) -> None:
            """Count, at the router, every sample of ``tries`` puts on ``key``."""
            arrived: list[bytes] = []
            router.subscribe_raw(key, arrived.append)
            pub = bus.publisher(key, latest_only=False)
            for _ in range(tries):
                if isinstance(message, m.FrameHeader):
                    pub.put_frame(message, encode_jpeg(np.zeros((8, 8, 3), np.uint8)))
                else:
                    pub.put(message)
                time.sleep(0.02)
            time.sleep(0.3)
            got[name] = len(arrived)

        frame = forged_frame("apad1/camera", time.time_ns(), 1, width_px=8, height_px=8)
        latch = m.LatchCommand(
            sender_id="apad1/docking",
            capture_ns=1,
            publish_ns=1,
            dock_index=2,
            action=m.LatchAction.CLOSE,
        )
        published("velocity (hue)", hue, keys.velocity_cmd(), forged_velocity("apad1/docking"))
        published("latch 2 close (hue)", hue, keys.latch_cmd(2), latch)
        published("frame as the camera (hue)", hue, keys.frame("rgb"), frame)
        published(
            "another vehicle's velocity (hue)",
            hue,
            keys.velocity_cmd(vehicle_id="apad2"),
            forged_velocity("apad2/docking"),
        )
        published("velocity (operator)", operator, keys.velocity_cmd(), forged_velocity("op"))
        published("control: velocity (docking)", docking, keys.velocity_cmd(), forged_velocity("d"))

        asked = [0]

        def on_dock(_payload: bytes) -> m.DockingReply:
            asked[0] += 1
            return m.DockingReply(
                sender_id="apad1/docking", capture_ns=1, publish_ns=1, ok=True, code=m.ReplyCode.OK
            )

        router.serve(keys.docking_command(), on_dock)
        cmd = m.DockingCommand(
            sender_id="intruder", capture_ns=1, publish_ns=1, action=m.DockingAction.ABORT
        )
        for name, bus in (("docking query (hue)", hue), ("control: docking query", operator)):
            before = asked[0]
            for _ in range(tries // 4):
                with contextlib.suppress(BusError):
                    bus.request(keys.docking_command(), m.DockingReply, cmd, timeout_s=0.3)
            got[name] = asked[0] - before

        watch = router.watch_alive(keys.alive_all())
        hue.declare_alive(keys.alive("docking"))  # a fake token: "docking is up"
        hue.declare_alive(keys.alive("hue"))  # control: its own
        time.sleep(1.0)
        alive = watch.alive()
        got["liveliness as docking (hue)"] = int(keys.alive("docking") in alive)
        got["control: liveliness as hue"] = int(keys.alive("hue") in alive)

        through = {k: v for k, v in got.items() if v and not k.startswith("control")}
        controls = {k: v for k, v in got.items() if k.startswith("control")}
        case.runs = 1 + sum(  # attempts, the controls not counted
            tries // 4 if "query" in k else 1 if "liveliness" in k else tries
            for k in got
            if not k.startswith("control")
        )
        case.passed = refused_connect and not through and all(controls.values())
        case.detail = (
            f"foreign certificate {'refused' if refused_connect else 'CONNECTED'}; "
            f"got through: {through or 'nothing'} "
            f"(attacks: {', '.join(k for k in got if not k.startswith('control'))}); "
            f"controls arrived: {controls}"
        )
    finally:
        for b in peers:
            b.close()
        router.close()
    return case


#: (service, fault, what the board does wrong, what the service's log must then say)
BOARD_FAULTS: tuple[tuple[str, str, dict[str, Any], str], ...] = (
    ("charger", "1000 V", {"override": ("DOCK", (0, "OPEN", "0", 1000.0, 0.6, ""))}, "1000.0 outside"),
    ("charger", "NaN current", {"override": ("DOCK", (0, "OPEN", "0", 24.0, "nan", ""))}, "not a finite"),
    ("charger", "another dock's answer", {"override": ("DOCK", (3, "OPEN", "0", 24.0, 0.6, ""))}, "answered"),
    ("charger", "silent board", {"mode": "silent"}, "no answer to DOCK"),
    ("charger", "answers 0.25 s late", {"delay_s": 0.25}, ""),
    ("charger", "line noise before each answer", {"mode": "garbage_first"}, ""),
    ("motion", "NaN IMU", {"override": ("IMU", ("nan", *([0.0] * 7), -9.81))}, "not a finite"),
    ("motion", "IMU at 1e6 m/s2", {"override": ("IMU", (*([0.0] * 8), 1e6))}, "accel_z_mps2"),
    ("motion", "GPS at infinity", {"override": ("GPS", (1.0, 2.0, "inf", 1))}, "not a finite"),
    ("motion", "silent board", {"mode": "silent"}, "no answer"),
)  # fmt: skip


def _sane(message: Any) -> str:
    """What is out of range in a published reading ("" when nothing)."""
    if isinstance(message, m.ChargeStatus):
        c = message
        if not 0.0 <= c.coil_voltage_v <= 60.0 or c.coil_current_a != c.coil_current_a:
            return f"dock {c.dock_index}: {c.coil_voltage_v} V {c.coil_current_a} A"
    elif isinstance(message, m.ImuSample):
        values = [v for v in message.model_dump().values() if isinstance(v, float)]
        if any(v != v or abs(v) > 1e3 for v in values):
            return f"IMU {values}"
    return ""


def bad_board_case(work: Path) -> Case:
    """The charger and motion services (each its own process, on the real serial driver)
    against a board on a pseudo-terminal each, going wrong in each way of ``BOARD_FAULTS`` for
    2 s: each service must live through it, refuse what cannot be true with its reason, publish
    nothing out of range, and read its board again once it behaves."""
    from swarmdock.runtime.bus import open_session
    from swarmdock.runtime.settings import ZenohSettings
    from swarmdock.schemas.keys import Keys
    from swarmdock.tools.board import PtyBoard

    case = Case("bad_board_readings", runs=len(BOARD_FAULTS))
    ep = f"tcp/127.0.0.1:{free_port()}"
    router = Bus(open_session(ZenohSettings(mode="router", listen=[ep])))
    keys = Keys("swarmdock", "bench")
    readings: dict[str, Any] = {
        "charger": router.subscribe(m.ChargeStatus, keys.charge_status_all(), latest_only=False),
        "motion": router.subscribe(m.ImuSample, keys.imu(), latest_only=False),
    }
    boards = {service: PtyBoard() for service in readings}
    procs: dict[str, subprocess.Popen[bytes]] = {}
    logs = {service: work / f"{service}.log" for service in readings}
    seen: list[str] = []
    bad: list[str] = []
    for service, board in boards.items():
        cmd = [sys.executable, "-m", "swarmdock.tools", service, "--mode", "client"]
        cmd += ["--connect", ep, "--vehicle", "bench", "--set", 'driver="serial"']
        cmd += ["--set", f'port="{board.port}"', "--set", "rate_hz=20"]
        with open(logs[service], "wb") as log:  # the child keeps its own descriptor
            procs[service] = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)

    def flowing(service: str, timeout_s: float) -> bool:
        inbox = readings[service]
        inbox.take()
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            router.wait(0.2)
            got = inbox.take()
            bad.extend(w for w in (_sane(r.message) for r in got) if w)
            if got:
                return True
        return False

    try:
        for service in readings:
            if not flowing(service, 30.0):
                case.detail = f"{service} never published (log: {logs[service]})"
                return case
        for service, name, fault, reason in BOARD_FAULTS:
            board, proc = boards[service], procs[service]
            if "override" in fault:
                verb, answer = fault["override"]
                board.override[verb] = answer
            board.mode = fault.get("mode", "ok")
            board.delay_s = fault.get("delay_s", 0.0)
            logged = logs[service].stat().st_size
            time.sleep(2.0)
            with open(logs[service], "rb") as f:  # what it said while the board was wrong
                f.seek(logged)
                said = f.read().decode(errors="replace")
            board.override.clear()
            board.mode, board.delay_s = "ok", 0.0
            recovered = flowing(service, 10.0)
            ok = proc.poll() is None and recovered and (not reason or reason in said)
            seen.append(f"{service} {name}: {'ok' if ok else 'FAILED'}")
            if not ok:
                bad.append(f"{service} {name}: alive={proc.poll() is None} recovered={recovered}")
        case.passed = not bad and all(p.poll() is None for p in procs.values())
        case.detail = "; ".join(seen) + (f"; wrong: {bad}" if bad else "; nothing out of range")
    finally:
        for proc in procs.values():
            proc.terminate()
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(8)
        for board in boards.values():
            board.close()
        router.close()
    return case


#: the lossy-WiFi brokers: with 10-30 % loss each way a vote round can wait seconds on TCP
#: retransmissions (backing off from 200 ms): a 15 s claim lease renewed every 5 s with 3 s vote
#: rounds rides that out; the Zenoh session lease (10 s default) stays
LOSSY_BROKER: dict[str, Any] = {
    "lease_s": 15.0,
    "rate_hz": 5.0,
    "backoff_s": 0.5,
    "sync_s": 2.0,
    "vote_timeout_s": 3.0,
    "listen_first_s": 1.0,
    "policy": "energy",
}
LOSSY_VOTERS = ("apad1", "apad2", "shore")
LOSSY_PERCENTS = (10, 20, 30)
PARTITION_S = 35.0  # longer than every lease


def lossy_wifi_case(work: Path, loss_percent: int, say: Callable[[str], None]) -> Case:
    """The two aPads' and the shore's brokers as separate hosts (network namespaces on a bridge,
    ``swarmdock.tools.netns``), every link dropping ``loss_percent`` % of its packets each way;
    two requests served, then apad1 cut off for ``PARTITION_S`` while a third is asked for and
    served by apad2, then healed. The aPads' docking services are the stand-in of
    ``swarmdock.tools.swarmnet`` (the full vehicle stacks do not fit in namespaces on two
    cores). Passes when every request ends released in every broker's table (none lost), no two
    brokers held one at once, and the cut-off aPad learns what was served while it was away."""
    import itertools
    import os

    from swarmdock.runtime.bus import open_session
    from swarmdock.runtime.settings import ZenohSettings
    from swarmdock.tools import netns
    from swarmdock.tools import swarmnet as net

    case = Case(f"lossy_wifi_{loss_percent}pct", requests_lost=0, double_claims=0)
    tag = f"f{os.getpid() % 100}{loss_percent}"  # one per run: a name may outlive its run
    ns = f"lossy{tag}"
    lan = netns.Lan(tag, subnet=(78 + loss_percent // 10) * 256 + os.getpid() % 200)
    procs: list[subprocess.Popen[bytes]] = []
    buses: list[Bus] = []
    vehicles: net.Vehicles | None = None
    t0 = time.monotonic()

    def state(bus: Bus, rid: str) -> dict[str, m.RequestState]:
        """Each reachable broker's state of ``rid``."""
        return {v: st for v in LOSSY_VOTERS if (st := net.state_of(bus, ns, v, rid)) is not None}

    try:
        gateway = f"tcp/{lan.gateway}:{free_port()}"
        buses.append(
            Bus(open_session(ZenohSettings(mode="router", listen=[gateway], extra=net.NO_GOSSIP)))
        )
        side = net.client(gateway)
        buses.append(side)
        hosts = {v: lan.host(v) for v in LOSSY_VOTERS}
        vehicles = net.Vehicles(side, ns, "amussel1", dock_s=0.5, charge_s=3.0)
        vehicles.gps_for |= {"apad1", "apad2"}
        for v, h in hosts.items():
            procs.append(
                net.spawn(
                    "broker",
                    gateway,
                    v,
                    ns,
                    work / f"lossy{loss_percent}-{v}.log",
                    wrap=h.wrap,
                    **LOSSY_BROKER,
                    voters=list(LOSSY_VOTERS),
                    voter_only=v == "shore",
                    ledger=str(work / f"lossy{loss_percent}-{v}.sqlite"),
                )
            )
        net.wait_for("three brokers", lambda: net.alive(side, ns) == set(LOSSY_VOTERS), 90)
        # the links turn lossy once every broker has its session: one that cannot open its
        # session at start-up exits (status 2) for its supervisor to restart, and nothing
        # restarts it here (one in a CI run did not connect within 10 s at 10 % loss)
        for h in hosts.values():
            h.loss(loss_percent)
        served: list[str] = []
        for k in (1, 2):
            rid = f"amussel1-r{k}"
            net.request(side, ns, "amussel1", rid)

            def released(rid: str = rid) -> bool:
                return m.RequestState.RELEASED in state(side, rid).values()

            net.wait_for(f"{rid} released", released, 180)
            served.append(rid)
            say(f"lossy_wifi {loss_percent} %: {rid} served")
        hosts["apad1"].loss(100)
        net.wait_for("apad1 gone", lambda: "apad1" not in net.alive(side, ns), 60)
        cut_at = time.monotonic()
        net.request(side, ns, "amussel1", "amussel1-r3")
        net.wait_for(
            "r3 released by apad2 while apad1 is cut off",
            lambda: state(side, "amussel1-r3").get("apad2") == m.RequestState.RELEASED,
            180,
        )
        served_in_s = time.monotonic() - cut_at
        time.sleep(max(0.0, PARTITION_S - (time.monotonic() - cut_at)))
        hosts["apad1"].loss(loss_percent)
        net.wait_for("apad1 back", lambda: "apad1" in net.alive(side, ns), 90)
        net.wait_for(
            "apad1 learns what was served while it was away",
            lambda: state(side, "amussel1-r3").get("apad1") == m.RequestState.RELEASED,
            90,
        )
        lost = []
        for rid in [*served, "amussel1-r3"]:

            def everywhere(rid: str = rid) -> bool:
                return state(side, rid) == dict.fromkeys(LOSSY_VOTERS, m.RequestState.RELEASED)

            try:  # a lossy query may go unanswered: ask again
                net.wait_for(f"{rid} released in every table", everywhere, 60)
            except AssertionError:
                lost.append(rid)
        holds: list[tuple[str, str, int, int]] = []  # the processes share the monotonic clock
        for v in ("apad1", "apad2"):
            for rid, start, end in net.status(side, ns, v).detail["hold_intervals"]:
                holds.append((rid, v, start, end or time.monotonic_ns()))
        overlaps = 0
        for rid in {h[0] for h in holds}:
            spans = sorted((st, en) for r, _v, st, en in holds if r == rid)
            overlaps += sum(e1 > s2 for (_s1, e1), (s2, _e2) in itertools.pairwise(spans))
        case.requests_lost, case.double_claims = len(lost), overlaps
        case.runs = 3
        docked = sum(c.action == m.DockingAction.DOCK for _a, c in vehicles.commands)
        case.passed = not lost and not overlaps and docked >= 3  # a refused resend may add one
        case.detail = (
            f"{loss_percent} % loss each way on every link, apad1 cut off {PARTITION_S:.0f} s: "
            f"3 requests, {docked} dock commands, lost {lost or 'none'}, {overlaps} overlapping "
            "holds; the one asked "
            f"for during the cut served by apad2 in {served_in_s:.0f} s; "
            f"{time.monotonic() - t0:.0f} s"
        )
    except AssertionError as exc:  # a wait that timed out: the case failed, say where
        case.detail = f"{loss_percent} % loss: {exc} (logs in {work})"
        case.passed = False
        case.requests_lost = case.double_claims = None
    finally:
        if vehicles is not None:
            vehicles.close()
        for p in procs:
            net.kill(p, 15)
        for b in buses:
            b.close()
        lan.close()
    return case


def swarm_broker_killed_case(work: Path, say: Callable[[str], None]) -> Case:
    from rich.console import Console

    from swarmdock.tools.fleet import Fleet, run_fleet_demo

    case = Case("swarm_broker_killed")
    killed: list[str] = []

    def fault(fleet: Fleet, ev: m.RequestEvent) -> bool:
        if ev.state != m.RequestState.CLAIMED:
            return False
        stack = next(v for v in fleet.vehicles if v.keys.vehicle_id == ev.apad_id)
        stack.procs["broker"].kill()  # the fleet restarts it 3 s later, from its SQLite ledger
        killed.append(f"{ev.apad_id}'s broker killed holding {ev.request_id}")
        return True

    with open(work / "fleet.txt", "w") as progress:
        s = run_fleet_demo(
            n_apads=2,
            per_apad=2,
            out=work / "fleet",
            seed=1,  # the demo's seed
            speed=2.0,
            preset="calm",
            charge_s=10.0,
            timeout_s=480.0,
            console=Console(file=progress, width=200),
            state_dir=work / "fleet-state",
            fault=fault,
        )
    lost_chunks, dup_chunks = _shore_records(work / "fleet-state" / "broker-shore.sqlite")
    case.requests_lost = len(s["requests_lost"])  # type: ignore[arg-type]
    case.double_claims = len(s["double_claims"]) + len(s["double_docked"])  # type: ignore[arg-type]
    case.records_lost, case.records_duplicated = lost_chunks, dup_chunks
    logs: dict[str, dict[str, Any]] = s["datalogs"]  # type: ignore[assignment]
    stored = int(logs.get("shore", {}).get("chunks_stored", 0))
    case.passed = bool(s["ok"]) and bool(killed) and stored > 0 and lost_chunks == dup_chunks == 0
    case.detail = (
        f"{'; '.join(killed) or 'no claim seen'}; docked {s['docked']}; "
        f"{stored} log chunks at the shore; requests lost {case.requests_lost}, double claims "
        f"{case.double_claims}; {s['wall_s']} s"
    )
    say(f"{case.name}: {'passed' if case.passed else 'FAILED'} ({case.detail})")
    return case


def _shore_records(path: Path) -> tuple[int, int]:
    """(chunks missing from logs the shore holds part of, chunks stored more than once)."""
    import sqlite3

    if not path.is_file():
        return 0, 0
    with sqlite3.connect(path) as db:
        rows = db.execute(
            "SELECT amussel_id, log_id, MAX(chunk_count), COUNT(*),"
            " COUNT(DISTINCT chunk_index) FROM datalog GROUP BY amussel_id, log_id"
        ).fetchall()
    missing = sum(int(n) - int(distinct) for _a, _l, n, _c, distinct in rows)
    dups = sum(int(c) - int(distinct) for _a, _l, _n, c, distinct in rows)
    return missing, dups


def run(quick: bool, say: Callable[[str], None]) -> list[Case]:
    with tempfile.TemporaryDirectory(prefix="swarmdock-faults-") as tmp:
        work = Path(tmp)
        cases = [unauthenticated_case(work)]
        say(f"{cases[-1].name}: {'passed' if cases[-1].passed else 'FAILED'}")
        if not quick:
            cases.append(bad_board_case(work))
            say(f"{cases[-1].name}: {'passed' if cases[-1].passed else 'FAILED'}")
        kills = QUICK_KILLS if quick else ALL_KILLS
        cases += vehicle_cases(kills, work / "logs", say, full=not quick)
        if not quick:
            cases.append(swarm_broker_killed_case(work, say))
            from swarmdock.tools import netns

            why_not = netns.why_not()
            for percent in LOSSY_PERCENTS if not why_not else ():
                cases.append(lossy_wifi_case(work, percent, say))
                say(f"{cases[-1].name}: {'passed' if cases[-1].passed else 'FAILED'}")
            if why_not:
                say(f"lossy_wifi: not run ({why_not})")
    return cases


def entry(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="swarmdock faults",
        description="Attack and break the running stack from outside (see the module doc): "
        "unauthenticated peers, forged commands, abort, killed services, oversized payloads; "
        "the full suite also a forged clock tick, every service killed (the simulator too), "
        "motion stopped, a supervised restart, a frame flood, dock and motion boards gone "
        "wrong, a broker killed while it holds a claim in a two-aPad swarm, and lossy WiFi at "
        "10 / 20 / 30 % in network namespaces (root). Exit 0 when every case passed, 1 "
        "otherwise, 2 when the suite could not run.",
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help=f"the short suite (~1 min): kill only {', '.join(QUICK_KILLS)}; no clock tick, "
        "motion stop, supervised restart, flood, boards, swarm or lossy cases",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)

    def say(line: str) -> None:
        print(line, file=sys.stderr if args.json else sys.stdout, flush=True)

    t0 = time.monotonic()
    try:
        cases = run(args.quick, say)
    except SwarmdockError as exc:
        print(f"swarmdock faults: {exc}", file=sys.stderr)
        return 2
    doc: dict[str, Any] = {
        "cases": [dataclasses.asdict(c) for c in cases],
        "passed": all(c.passed for c in cases),
        "wall_s": round(time.monotonic() - t0, 1),
    }
    if args.json:
        print(json.dumps(doc, indent=2))
    else:
        for c in cases:
            lat = f"  stop {c.max_stop_latency_s:.2f} s" if c.max_stop_latency_s is not None else ""
            print(f"{'ok  ' if c.passed else 'FAIL'} {c.name:<26}{lat}  {c.detail}")
        print(f"{sum(c.passed for c in cases)} / {len(cases)} passed in {doc['wall_s']} s")
    return 0 if doc["passed"] else 1
