"""The docking state machine: Search, Approach, Grasp, Idle, the undock manoeuvre, retries and a
safe stop. Pure Python: inputs in, outputs out, time given by the caller; no Zenoh.

One attempt: PAN (turn the camera to the chosen dock, then fine-align) -> SEARCH (rotate at
r_search until the filter confirms a target) -> APPROACH (guidance laws 1-4) -> GRASP (the
estimate fell below the height threshold: close the latch; docked on a *rising edge* of the
dock's charging status) -> IDLE. Latch closed but no charging -> BACKOFF (open, reverse) and
retry, a bounded number of times. UNDOCK opens the dock and reverses for 10 s.

Safety: whenever an input the current phase needs is stale or missing (track, charge status,
pan state, an upstream service's liveliness), the machine goes to SAFE_STOP and outputs zero
speed references until the inputs have been fresh again for ``resume_after_s``.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from swarmdock.schemas.messages import (
    ChargeStatus,
    DockingAction,
    DockingEventKind,
    DockingPhase,
    GpsFix,
    ImuSample,
    LatchAction,
    LatchState,
    PanAlignment,
    PanState,
    ReplyCode,
    Track,
    WaterCondition,
)
from swarmdock.services.docking.guidance import (
    RegulatorParams,
    dock_velocity,
    surge_ref_mps,
    yaw_rate_ref_radps,
)
from swarmdock.services.docking.params import MachineParams

P = DockingPhase
MOVING = {P.SEARCH, P.APPROACH, P.GRASP, P.BACKOFF, P.UNDOCK, P.PAN, P.GOTO}


@dataclass(frozen=True)
class Inputs:
    now_ns: int
    track: Track | None = None
    charge: dict[int, ChargeStatus] = field(default_factory=dict)
    pan: PanState | None = None
    #: the newest fine-alignment measurement from the align service (the machine judges its age)
    alignment: PanAlignment | None = None
    missing_upstream: tuple[str, ...] = ()
    condition: WaterCondition = WaterCondition.CALM
    gps: GpsFix | None = None
    imu: ImuSample | None = None
    #: the attempt's aMussel as it last reported itself: north, east (m) and when (ns)
    target_fix: tuple[float, float, int] | None = None


@dataclass(frozen=True)
class Event:
    kind: DockingEventKind
    message: str = ""
    duration_s: float | None = None
    #: set where the event names its own dock / aMussel (DOCKED: the one the board reports)
    dock_index: int | None = None
    amussel_id: str | None = None


@dataclass
class Outputs:
    surge_mps: float = 0.0
    sway_mps: float = 0.0
    yaw_rate_radps: float = 0.0
    latch: list[tuple[int, LatchAction]] = field(default_factory=list)
    pan: tuple[int, float] | None = None  # (dock, fine offset rad)
    want_alignment: bool = False
    events: list[Event] = field(default_factory=list)
    reason: str = ""
    cause_capture_ns: int = 0


@dataclass(frozen=True)
class Reply:
    ok: bool
    code: ReplyCode
    message: str


@dataclass
class Attempt:
    amussel_id: str
    dock_index: int
    started_s: float
    retries: int = 0
    attempt: int = 1


class DockingMachine:
    def __init__(self, params: MachineParams | None = None) -> None:
        self.p = params or MachineParams()
        self.phase = P.IDLE
        self.attempt: Attempt | None = None
        self.undock_dock: int | None = None
        self.goto_target: tuple[float, float, float] | None = None  # north, east, tolerance
        self._undock_open_sent, self._undock_open_sent_s = False, 0.0
        self.occupied: dict[int, str] = {}
        self.pan_offset_rad = [0.0, 0.0, 0.0, 0.0]
        self.condition = WaterCondition.CALM
        self._phase_since_s = 0.0
        self._resume_phase: DockingPhase | None = None
        #: time already spent in the interrupted phase: a resume continues its timers (an
        #: UNDOCK stopped by stale inputs twice still ends after undock_s of moving)
        self._resume_elapsed_s = 0.0
        self._fresh_since_s: float | None = None
        self._align_iter = 0
        self._align_used_ns = -1
        self._charging_at_grasp = False
        self._latch_closed_at_s: float | None = None
        self.reason = ""
        self.history: deque[tuple[float, DockingPhase]] = deque(maxlen=200)
        self._events: list[Event] = []
        self._rejecting = False  # the search is passing over a target that is not the one
        self._search_turn = 0.0  # this search's direction (+1 clockwise), chosen at its start

    # --- what survives a restart ---------------------------------------------------------
    def snapshot(self) -> dict[str, Any]:
        """The state a restarted service needs: dock occupancy, the learned pan offsets, and
        what the machine was doing (JSON-ready)."""
        a = self.attempt
        phase = (
            self._resume_phase if self.phase == P.SAFE_STOP and self._resume_phase else self.phase
        )
        return {
            "occupied": {str(d): mid for d, mid in sorted(self.occupied.items())},
            "pan_offset_rad": list(self.pan_offset_rad),
            "phase": phase.value,
            "attempt": {
                "amussel_id": a.amussel_id,
                "dock_index": a.dock_index,
                "attempt": a.attempt,
            }
            if a
            else None,
            "undock_dock": self.undock_dock,
        }

    def restore(self, snap: dict[str, Any], now_s: float) -> str:
        """Take a snapshot of a previous run; an attempt, undock or goto it was in the middle
        of is ended with a reason (never resumed blind: the vehicle has moved on since). Returns
        that reason ("" when the machine was idle)."""
        self.occupied = {int(d): str(mid) for d, mid in snap.get("occupied", {}).items()}
        offsets = snap.get("pan_offset_rad") or []
        if len(offsets) == len(self.pan_offset_rad):
            self.pan_offset_rad = [float(x) for x in offsets]
        phase = str(snap.get("phase", P.IDLE.value))
        if phase == P.IDLE.value:
            return ""
        a = snap.get("attempt")
        what = (
            f"docking {a['amussel_id']} at dock {a['dock_index']}"
            if a
            else f"undocking dock {snap['undock_dock']}"
            if snap.get("undock_dock") is not None
            else phase
        )
        why = f"the docking service restarted during {phase} ({what}): ended; command it again"
        kind = DockingEventKind.ATTEMPT_FAILED if a else DockingEventKind.ABORTED
        self._events.append(Event(kind, why))
        self._goto(P.IDLE, now_s, why)
        return why

    # --- commands ---------------------------------------------------------------------------
    def command(
        self,
        action: DockingAction,
        *,
        dock_index: int | None,
        amussel_id: str | None,
        now_s: float,
        target: tuple[float, float, float] | None = None,
    ) -> Reply:
        busy = self.phase not in (P.IDLE,) or self._resume_phase is not None
        if action == DockingAction.STATUS:
            return Reply(True, ReplyCode.OK, f"phase {self.phase.value}")
        if action == DockingAction.ABORT:
            was = self.phase
            self.attempt, self.undock_dock, self._resume_phase = None, None, None
            self.goto_target = None
            self._goto(P.IDLE, now_s, "aborted by command")
            self._events.append(Event(DockingEventKind.ABORTED, f"aborted in {was.value}"))
            return Reply(True, ReplyCode.OK, f"aborted ({was.value})")
        if action == DockingAction.GOTO:
            if target is None:
                return Reply(False, ReplyCode.BAD_REQUEST, "goto needs north_m and east_m")
            if busy:
                return Reply(
                    False, ReplyCode.BUSY, f"busy in phase {self.phase.value}; abort first"
                )
            self.goto_target = target
            self._goto(P.GOTO, now_s, f"driving to ({target[0]:.1f}, {target[1]:.1f}) m")
            return Reply(True, ReplyCode.OK, f"driving to ({target[0]:.1f}, {target[1]:.1f}) m")
        if dock_index is None:
            return Reply(False, ReplyCode.BAD_REQUEST, f"{action.value} needs dock_index (0..3)")
        if busy:
            return Reply(False, ReplyCode.BUSY, f"busy in phase {self.phase.value}; abort first")
        if action == DockingAction.DOCK:
            if not amussel_id:
                return Reply(False, ReplyCode.BAD_REQUEST, "dock needs amussel_id")
            if dock_index in self.occupied:
                return Reply(
                    False,
                    ReplyCode.DOCK_OCCUPIED,
                    f"dock {dock_index} holds {self.occupied[dock_index]}",
                )
            held = [d for d, mid in self.occupied.items() if mid == amussel_id]
            if held:
                return Reply(
                    False,
                    ReplyCode.BAD_REQUEST,
                    f"{amussel_id} is already docked at dock {held[0]}",
                )
            self.attempt = Attempt(amussel_id, dock_index, now_s)
            self._align_iter = 0
            self._events.append(
                Event(DockingEventKind.ATTEMPT_STARTED, f"dock {amussel_id} at dock {dock_index}")
            )
            self._goto(P.PAN, now_s, "turning the camera to the dock")
            return Reply(True, ReplyCode.OK, f"docking {amussel_id} at dock {dock_index}")
        if action == DockingAction.UNDOCK:
            if dock_index not in self.occupied:
                return Reply(False, ReplyCode.DOCK_EMPTY, f"dock {dock_index} is empty")
            self.undock_dock = dock_index
            self._undock_open_sent, self._undock_open_sent_s = False, now_s
            self._goto(P.UNDOCK, now_s, f"releasing {self.occupied[dock_index]}")
            return Reply(True, ReplyCode.OK, f"undocking dock {dock_index}")
        return Reply(False, ReplyCode.BAD_REQUEST, f"unknown action {action}")

    # --- the cycle --------------------------------------------------------------------------
    def regulator(self) -> RegulatorParams:
        return self.p.turbulent if self.condition == WaterCondition.TURBULENT else self.p.calm

    def step(self, inp: Inputs) -> Outputs:
        now_s = inp.now_ns * 1e-9
        out = Outputs()
        self._update_condition(inp, out)
        self._learn_occupancy(inp)
        stale = self._stale(inp, now_s)
        if self.phase == P.SAFE_STOP:
            if stale:
                self._fresh_since_s = None
                out.reason = stale
            else:
                self._fresh_since_s = (
                    self._fresh_since_s if self._fresh_since_s is not None else now_s
                )
                if now_s - self._fresh_since_s >= self.p.resume_after_s:
                    interrupted = self._resume_phase or P.IDLE
                    resume = P.SEARCH if interrupted == P.APPROACH else interrupted
                    self._resume_phase = None  # (APPROACH: re-acquire before steering again)
                    self._goto(resume, now_s, "inputs fresh again: resuming")
                    if resume == interrupted:
                        self._phase_since_s = now_s - self._resume_elapsed_s
            self._flush_events(out)
            return out
        if stale and self.phase in MOVING:
            self._resume_phase = self.phase
            self._resume_elapsed_s = now_s - self._phase_since_s
            self._fresh_since_s = None
            self._events.append(Event(DockingEventKind.SAFE_STOP, stale))
            self._goto(P.SAFE_STOP, now_s, stale)
            out.reason = stale
            self._flush_events(out)
            return out
        handler = {
            P.IDLE: self._idle,
            P.PAN: self._pan,
            P.SEARCH: self._search,
            P.APPROACH: self._approach,
            P.GRASP: self._grasp,
            P.BACKOFF: self._backoff,
            P.UNDOCK: self._undock,
            P.GOTO: self._drive_to_point,
        }[self.phase]
        handler(inp, now_s, out)
        out.reason = out.reason or self.reason
        self._flush_events(out)
        return out

    def fail_safe(self, now_s: float, why: str) -> Outputs:
        """An error outside the machine's control: zero references, hold in SAFE_STOP."""
        if self.phase != P.SAFE_STOP:
            self._resume_phase = self.phase
            self._resume_elapsed_s = now_s - self._phase_since_s
            self._events.append(Event(DockingEventKind.SAFE_STOP, why))
            self._goto(P.SAFE_STOP, now_s, why)
        out = Outputs(reason=why)
        self._flush_events(out)
        return out

    # --- phases -----------------------------------------------------------------------------
    def _idle(self, inp: Inputs, now_s: float, out: Outputs) -> None:
        pass  # zero references: hold position while docked aMussels charge

    def _pan(self, inp: Inputs, now_s: float, out: Outputs) -> None:
        assert self.attempt is not None
        dock = self.attempt.dock_index
        if now_s - self._phase_since_s > self.p.pan_timeout_s:
            self.reason = "pan alignment timed out: searching with the coarse preset"
            self._goto(P.SEARCH, now_s, self.reason)
            return
        out.pan = (dock, self.pan_offset_rad[dock])
        pan = inp.pan
        if pan is None or pan.dock_index != dock or pan.moving or now_s - self._phase_since_s < 0.3:
            return
        out.want_alignment = True
        a = inp.alignment
        settled_ns = int((self._phase_since_s + 0.3) * 1e9)
        if (
            a is None
            or a.dock_index != dock
            or a.capture_ns < settled_ns  # taken before the pan settled on its latest command
            or a.capture_ns == self._align_used_ns
        ):
            return
        self._align_used_ns = a.capture_ns
        if not a.found:
            return
        if (
            abs(a.offset_rad) <= self.p.align_tolerance_rad
            or self._align_iter >= self.p.align_max_iterations
        ):
            self._goto(
                P.SEARCH,
                now_s,
                f"camera on dock {dock} (offset {self.pan_offset_rad[dock]:+.3f} rad); searching",
            )
            return
        self._align_iter += 1
        self.pan_offset_rad[dock] = max(-0.5, min(0.5, self.pan_offset_rad[dock] + a.offset_rad))
        out.pan = (dock, self.pan_offset_rad[dock])
        self._phase_since_s = now_s  # wait for the pan to move again

    def expected_bearing_rad(self, inp: Inputs) -> tuple[float, float] | None:
        """Where the attempt's aMussel should be, from the position it last reported: its
        bearing from the camera's axis (clockwise, rad) and the gate a target found there must
        be inside; None when it cannot be judged (no fresh position, fix, heading or pan, or
        too near for the GPS to tell)."""
        p, fix = self.p, inp.target_fix
        if p.target_bearing_gate_rad <= 0 or fix is None:
            return None
        if inp.gps is None or inp.imu is None or inp.pan is None:
            return None
        if (inp.now_ns - fix[2]) * 1e-9 > p.target_position_max_age_s:
            return None
        dn, de = fix[0] - inp.gps.north_m, fix[1] - inp.gps.east_m
        dist_m = math.hypot(dn, de)
        if dist_m < p.target_check_min_m:
            return None
        # bearings clockwise from north; the camera looks along the hull's heading + the pan
        rel = math.atan2(de, dn) - inp.imu.yaw_rad - inp.pan.angle_rad
        std_m = p.target_position_std_m + inp.gps.std_m
        return (
            math.atan2(math.sin(rel), math.cos(rel)),
            p.target_bearing_gate_rad + math.atan2(2.0 * std_m, dist_m),
        )

    def bearing_mismatch_rad(self, inp: Inputs) -> tuple[float, float] | None:
        """How far the track's bearing is from the expected one, and the gate (rad)."""
        expected = self.expected_bearing_rad(inp)
        if expected is None or inp.track is None:
            return None
        seen = math.atan(inp.track.ex_norm * (self.p.up_width_px / 2) / self.p.focal_px)
        off = seen - expected[0]
        return math.atan2(math.sin(off), math.cos(off)), expected[1]

    def _search(self, inp: Inputs, now_s: float, out: Outputs) -> None:
        assert self.attempt is not None
        t = inp.track if inp.track is not None and inp.track.valid else None
        judged = self.bearing_mismatch_rad(inp) if t is not None else None
        if t is not None and judged is not None and abs(judged[0]) > judged[1]:
            if not self._rejecting:  # said once per target passed over, not every cycle
                self._events.append(
                    Event(
                        DockingEventKind.TARGET_REJECTED,
                        f"target at ex={t.ex_norm:+.2f} is {math.degrees(judged[0]):+.0f} deg "
                        f"from where {self.attempt.amussel_id} reports itself: searching on",
                    )
                )
            self._rejecting = True
        elif t is not None:
            self._rejecting = False
            self._events.append(
                Event(
                    DockingEventKind.TARGET_FOUND,
                    f"target at ex={t.ex_norm:+.2f} ey={t.ey_norm:+.2f}",
                )
            )
            self._goto(P.APPROACH, now_s, "approaching")
            self._approach(inp, now_s, out)
            return
        else:
            self._rejecting = False  # nothing in view: the next target is a new one
        if now_s - self._phase_since_s > self.p.search_timeout_s:
            self._fail(now_s, f"no aMussel found in {self.p.search_timeout_s:.0f} s of search")
            return
        out.yaw_rate_radps = self._search_yaw_rate(inp)

    def _search_yaw_rate(self, inp: Inputs) -> float:
        """r_search, the shorter way round to where the aMussel says it is, that way for the
        whole search (a full turn if it is not there); clockwise, as the paper, without a
        position to go by."""
        if self._search_turn == 0.0:
            expected = self.expected_bearing_rad(inp)
            self._search_turn = -1.0 if expected is not None and expected[0] < 0 else 1.0
        return self._search_turn * self.regulator().r_search_radps

    def _approach(self, inp: Inputs, now_s: float, out: Outputs) -> None:
        assert self.attempt is not None
        t = inp.track
        if t is None or not t.valid or t.since_measurement_s > self.p.lost_after_s:
            self._events.append(Event(DockingEventKind.TARGET_LOST, t.reason if t else "no track"))
            self._goto(P.SEARCH, now_s, "target lost: searching again")
            out.yaw_rate_radps = self._search_yaw_rate(inp)
            return
        if now_s - self._phase_since_s > self.p.approach_timeout_s:
            self._fail(now_s, "approach took too long")
            return
        reg = self.regulator()
        u = surge_ref_mps(t.ex_norm, reg)
        out.surge_mps, out.sway_mps = dock_velocity(u, self.attempt.dock_index)
        out.yaw_rate_radps = yaw_rate_ref_radps(t.ex_norm, reg)
        out.cause_capture_ns = t.capture_ns
        if t.ey_norm < self.p.height_threshold_ey:
            dock = self.attempt.dock_index
            ch = inp.charge.get(dock)
            self._charging_at_grasp = bool(ch and ch.charging)
            self._latch_closed_at_s = None
            out.latch.append((dock, LatchAction.CLOSE))
            self._goto(
                P.GRASP, now_s, f"height threshold reached (ey={t.ey_norm:+.2f}): closing latch"
            )

    def _grasp(self, inp: Inputs, now_s: float, out: Outputs) -> None:
        assert self.attempt is not None
        dock = self.attempt.dock_index
        ch = inp.charge.get(dock)
        closed = ch is not None and ch.latch == LatchState.CLOSED
        if not closed and now_s - self._phase_since_s < self.p.grasp_push_s:
            # keep closing in (guidance laws 1-4 while the track holds) until the latch shuts
            reg = self.regulator()
            t = inp.track
            ex = t.ex_norm if t is not None and t.valid else 0.0
            out.surge_mps, out.sway_mps = dock_velocity(surge_ref_mps(ex, reg), dock)
            out.yaw_rate_radps = yaw_rate_ref_radps(ex, reg) if t is not None and t.valid else 0.0
        if closed and self._latch_closed_at_s is None:
            self._latch_closed_at_s = now_s
            self._events.append(Event(DockingEventKind.LATCH_CLOSED, f"dock {dock}"))
        charging = bool(ch and ch.charging)
        if charging and not self._charging_at_grasp:  # the rising edge: docked
            out.surge_mps = out.sway_mps = out.yaw_rate_radps = 0.0
            # the dock board says who is in the dock: another aMussel may have floated in first
            asked = self.attempt.amussel_id
            captured = ch.amussel_id if ch is not None and ch.amussel_id else asked
            self.occupied[dock] = captured
            dur = now_s - self.attempt.started_s
            note = "" if captured == asked else f" (asked for {asked})"
            self._events.append(
                Event(
                    DockingEventKind.DOCKED,
                    f"{captured} charging at dock {dock}{note}",
                    dur,
                    dock_index=dock,
                    amussel_id=captured,
                )
            )
            self.attempt = None
            self._goto(P.IDLE, now_s, f"docked at dock {dock}")
            return
        self._charging_at_grasp = charging
        if now_s - self._phase_since_s > self.p.grasp_timeout_s:
            self._events.append(
                Event(
                    DockingEventKind.GRASP_FAILED,
                    f"dock {dock}: latch closed but no charging"
                    if self._latch_closed_at_s
                    else f"dock {dock}: latch did not close",
                )
            )
            out.latch.append((dock, LatchAction.OPEN))
            self._goto(P.BACKOFF, now_s, "grasp failed: backing off")

    def _backoff(self, inp: Inputs, now_s: float, out: Outputs) -> None:
        assert self.attempt is not None
        dock = self.attempt.dock_index
        if now_s - self._phase_since_s < self.p.backoff_s:
            out.surge_mps, out.sway_mps = dock_velocity(-self.p.backoff_surge_mps, dock)
            return
        self.attempt.retries += 1
        if self.attempt.retries > self.p.max_retries:
            self._fail(now_s, f"gave up after {self.p.max_retries} retries at dock {dock}")
            return
        self.attempt.attempt += 1
        self._goto(P.SEARCH, now_s, f"retry {self.attempt.retries}/{self.p.max_retries}")

    def _drive_to_point(self, inp: Inputs, now_s: float, out: Outputs) -> None:
        """Go to a point: the yaw-rate law (2) on the bearing error, the surge law (1) on it
        too (slow while turning), slowing down inside ``goto_slow_radius_m``."""
        assert self.goto_target is not None and inp.gps is not None and inp.imu is not None
        north, east, tol = self.goto_target
        dn, de = north - inp.gps.north_m, east - inp.gps.east_m
        dist = math.hypot(dn, de)
        if dist <= tol:
            self._events.append(Event(DockingEventKind.ARRIVED, f"within {dist:.2f} m of the goal"))
            self.goto_target = None
            self._goto(P.IDLE, now_s, "arrived")
            return
        if now_s - self._phase_since_s > self.p.goto_timeout_s:
            self.goto_target = None
            self._events.append(Event(DockingEventKind.ATTEMPT_FAILED, "goto timed out"))
            self._goto(P.IDLE, now_s, f"goto timed out {dist:.1f} m from the goal")
            return
        err = math.atan2(
            math.sin(math.atan2(de, dn) - inp.imu.yaw_rad),
            math.cos(math.atan2(de, dn) - inp.imu.yaw_rad),
        )
        reg = self.regulator()
        out.yaw_rate_radps = yaw_rate_ref_radps(err, reg)
        out.surge_mps = (
            self.p.goto_speed_mps
            * math.exp(-(err**2) / (2 * self.p.goto_sigma_rad**2))
            * min(1.0, dist / self.p.goto_slow_radius_m)
        )

    def _undock(self, inp: Inputs, now_s: float, out: Outputs) -> None:
        assert self.undock_dock is not None
        dock = self.undock_dock
        ch = inp.charge.get(dock)
        # open on the first cycle of the phase, and again while the board still says closed
        # (a lost command must not leave the aMussel latched while we reverse away)
        if not self._undock_open_sent or (
            ch is not None
            and ch.latch == LatchState.CLOSED
            and now_s - self._undock_open_sent_s > 2.0
        ):
            out.latch.append((dock, LatchAction.OPEN))
            self._undock_open_sent, self._undock_open_sent_s = True, now_s
        if now_s - self._phase_since_s < self.p.undock_s:
            out.surge_mps, out.sway_mps = dock_velocity(-self.p.undock_surge_mps, dock)
            return
        released = self.occupied.pop(dock, None)
        self.undock_dock = None
        self._events.append(
            Event(
                DockingEventKind.UNDOCKED,
                f"{released} released from dock {dock}",
                self.p.undock_s,
                dock_index=dock,
                amussel_id=released if released and released != "unknown" else None,
            )
        )
        self._goto(P.IDLE, now_s, f"dock {dock} free")

    # --- helpers ----------------------------------------------------------------------------
    def _fail(self, now_s: float, why: str) -> None:
        if self.attempt is not None:
            self._events.append(
                Event(DockingEventKind.ATTEMPT_FAILED, why, now_s - self.attempt.started_s)
            )
        self.attempt = None
        self._goto(P.IDLE, now_s, why)

    def _goto(self, phase: DockingPhase, now_s: float, why: str) -> None:
        if phase != self.phase:
            self._events.append(
                Event(DockingEventKind.PHASE_CHANGED, f"{self.phase.value} -> {phase.value}: {why}")
            )
            if phase == P.SEARCH:  # a new search chooses its way round again
                self._search_turn, self._rejecting = 0.0, False
        self.phase = phase
        self._phase_since_s = now_s
        self.reason = why
        self.history.append((now_s, phase))

    def _flush_events(self, out: Outputs) -> None:
        out.events.extend(self._events)
        self._events.clear()

    def _update_condition(self, inp: Inputs, out: Outputs) -> None:
        want = inp.condition if self.p.condition == "auto" else WaterCondition(self.p.condition)
        if want != self.condition:
            self.condition = want
            self._events.append(
                Event(DockingEventKind.CONDITION_CHANGED, f"{want.value} parameters")
            )

    def _learn_occupancy(self, inp: Inputs) -> None:
        """Docks that charge an aMussel the machine did not dock itself (after a restart)."""
        for dock, ch in inp.charge.items():
            if (
                ch.charging
                and dock not in self.occupied
                and not (self.attempt and self.attempt.dock_index == dock)
            ):
                self.occupied[dock] = ch.amussel_id or "unknown"

    def _stale(self, inp: Inputs, now_s: float) -> str:
        """Why the inputs the current phase needs are not usable, or ""."""
        if self.phase not in MOVING and self.phase != P.SAFE_STOP:
            return ""
        if inp.missing_upstream:
            return f"upstream service(s) gone: {', '.join(inp.missing_upstream)}"
        phase = self._resume_phase if self.phase == P.SAFE_STOP else self.phase
        p = self.p

        def age(stamp_ns: int) -> float:
            return (inp.now_ns - stamp_ns) * 1e-9

        if inp.pan is None or age(inp.pan.publish_ns) > p.pan_max_age_s:
            return "pan state stale or missing"
        dock = self.attempt.dock_index if self.attempt else self.undock_dock
        if dock is not None:
            ch = inp.charge.get(dock)
            if ch is None or age(ch.publish_ns) > p.charge_max_age_s:
                return f"charge status of dock {dock} stale or missing"
        if phase == P.GOTO:
            if inp.gps is None or age(inp.gps.publish_ns) > p.gps_max_age_s:
                return "GPS fix stale or missing"
            if inp.imu is None or age(inp.imu.publish_ns) > p.imu_max_age_s:
                return "IMU heading stale or missing"
        if phase in (P.SEARCH, P.APPROACH) and (
            inp.track is None or age(inp.track.publish_ns) > p.track_max_age_s
        ):
            return "track stale or missing"
        return ""
