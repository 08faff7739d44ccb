"""When the tracking filter closes a cycle, and what goes into it (pure: no bus, no clock).

Cycles follow the camera: each hue (or IR) detection, found or not, closes the cycle at its
frame's capture time. When those stop, a cycle is closed every ``cycle_s`` once the next frame's
detection is overdue: later than the camera's observed frame period plus the detector's observed
latency (the slowest of the last few) plus ``grace_s``, so a real camera whose frames come every
~103 ms and are detected ~60 ms later never gets an empty cycle wedged before each frame, and the
filter still predicts, discontinues and reports honestly when frames stop. Network detections only add measurements (replayed into the cycle of their frame).
Before fusing, the camera's wave pitch and roll (from the IMU at each frame's capture time) are
undone, and each cycle's prediction is moved by the aPad's own turn since the cycle before (the
IMU's yaw rate, integrated), so a coasting track stays on a cap that sweeps across the image.
While idle, the service checks the IMU's signs against the detections' motion (``imu_signs``),
leaving out what the camera sees while it faces a dock that holds an aMussel: that one moves with
the aPad, so its detections stay put while the IMU says the aPad turns and pitches.
"""

from __future__ import annotations

import collections
import math
from collections.abc import Iterable, Sequence

from swarmdock.schemas.messages import BoxNorm, Detection, WaterCondition
from swarmdock.schemas.vehicle import DOCK_SPACING_RAD, dock_bearing_rad
from swarmdock.services.fusion.filter import AttitudeHistory, Estimate, TrackingFilter, level_seen
from swarmdock.services.fusion.imu_signs import ImuSignCheck

#: the detector sources whose frames set the cycle (the network is late and sparser)
CLOCK_SOURCES = frozenset({"hue", "ir"})
#: how many recent frames the period and latency estimates look back over
_RECENT = 20
#: detections waiting for the IMU's sign check (it runs while the service is idle)
_IMU_BACKLOG = 200


class FusionCycler:
    def __init__(
        self,
        filt: TrackingFilter,
        *,
        grace_s: float,
        max_wait_s: float = 1.0,
        pitch_compensation: bool,
        focal_px: float,
        up_height_px: float,
        up_width_px: float = 0.0,
        roll_compensation: bool = False,
        self_mask: Sequence[BoxNorm] = (),
        yaw_compensation: bool = False,
        max_yaw_rate_radps: float = 3.0,
    ) -> None:
        self.filt = filt
        #: move each cycle's prediction by the IMU's turn (the filter needs its geometry)
        self.yaw_compensation = yaw_compensation and filt.geometry is not None
        self.yaw_compensated = 0
        #: IMU samples whose yaw rate no hull reaches (a glitch, a bad board): left out, so
        #: one spike cannot throw the track off the image
        self.max_yaw_rate_radps = max_yaw_rate_radps
        self.imu_implausible = 0
        #: where the aPad sees itself (its dock prongs, its hull) in the upright image: a
        #: detection centred there is the vehicle, never the aMussel
        self.self_mask = list(self_mask)
        self.masked = 0
        self.cycle_ns = int(filt.params.cycle_s * 1e9)
        self.grace_ns = int(grace_s * 1e9)
        self.max_wait_ns = int(max_wait_s * 1e9)
        self._periods_ns: collections.deque[int] = collections.deque(maxlen=_RECENT)
        self._lags_ns: collections.deque[int] = collections.deque(maxlen=_RECENT)
        self._last_frame_ns: int | None = None
        self._anchor_ns: int | None = None
        self.pitch_compensation = pitch_compensation
        #: undo the camera's roll too (needs the image's width)
        self.roll_compensation = roll_compensation and pitch_compensation and up_width_px > 0
        self.focal_px, self.up_height_px, self.up_width_px = focal_px, up_height_px, up_width_px
        self.attitude = AttitudeHistory()
        #: the IMU's signs checked against the detections' motion (the status' ``imu_check``)
        self.imu_signs = (
            ImuSignCheck(filt.geometry) if pitch_compensation and filt.geometry else None
        )
        #: (source, capture, ex, ey, pan at arrival, usable) of the detections not yet checked
        self._imu_pending: list[tuple[str, int, float, float, float, bool]] = []
        self.pan_rad = 0.0
        #: docks whose latch is not open (the dock boards'): an aMussel held there turns and
        #: pitches with the aPad, so the camera facing it sees it stay put
        self.held_docks: frozenset[int] = frozenset()
        #: detections left out of the IMU's check because the camera faced such a dock
        self.imu_check_held = 0
        self.compensated = 0
        self.last_t_ns: int | None = None
        self._close_at: list[int] = []

    def set_condition(self, condition: WaterCondition) -> None:
        self.filt.turbulent = condition == WaterCondition.TURBULENT

    def imu(
        self, capture_ns: int, *, roll_rad: float, pitch_rad: float, yaw_rate_radps: float = 0.0
    ) -> bool:
        """Keep one IMU sample; False (and counted) when its yaw rate is not plausible."""
        if abs(yaw_rate_radps) > self.max_yaw_rate_radps:
            self.imu_implausible += 1
            return False
        self.attitude.add(capture_ns, roll_rad, pitch_rad, yaw_rate_radps)
        return True

    def pan(self, angle_rad: float) -> None:
        self.pan_rad = angle_rad

    def docks_holding(self, docks: Iterable[int]) -> None:
        """The docks whose latch is not open: what the camera sees facing one of them is the
        aMussel held there (or nothing), never a test of the IMU."""
        self.held_docks = frozenset(docks)

    def facing_held_dock(self) -> bool:
        """The camera's pan is nearer a holding dock's bearing than half the docks' spacing."""
        for dock in self.held_docks:
            off = self.pan_rad - dock_bearing_rad(dock)
            if abs(math.atan2(math.sin(off), math.cos(off))) < DOCK_SPACING_RAD / 2:
                return True
        return False

    def level_of(self, d: Detection) -> tuple[float, float]:
        """The detection's (ex, ey) as the camera at its mount's tilt, without the waves' pitch
        (and roll, with ``roll_compensation``), would have seen it, when the IMU allows."""
        if not self.pitch_compensation:
            return d.ex_norm, d.ey_norm
        att = self.attitude.camera_attitude(d.capture_ns, self.pan_rad)
        if att is None:
            return d.ex_norm, d.ey_norm
        self.compensated += 1
        return level_seen(
            d.ex_norm,
            d.ey_norm,
            att[0],
            att[1] if self.roll_compensation else None,
            focal_px=self.focal_px,
            up_width_px=self.up_width_px,
            up_height_px=self.up_height_px,
        )

    def check_imu(self) -> None:
        """Hand the detections since the last call to the IMU's sign check (the service calls
        it while idle, off the frame -> command path; the detections wait until then, and
        those beyond the last ``_IMU_BACKLOG`` are dropped from the check, not from fusing)."""
        if self.imu_signs is None:
            return
        pending, self._imu_pending = self._imu_pending, []
        if self._periods_ns:  # consecutive frames: within 1.5 of the camera's frame periods
            self.imu_signs.max_gap_ns = int(1.5 * self._period_ns())
        for source, capture_ns, ex, ey, pan_rad, usable in pending:
            if not usable:
                self.imu_signs.forget(source)
                continue
            att = self.attitude.camera_attitude(capture_ns, pan_rad)
            self.imu_signs.add(source, capture_ns, ex, ey, att, self.attitude.yaw_change)

    def _in_self_mask(self, ex: float, ey: float) -> bool:
        return any(b.x_min <= ex <= b.x_max and b.y_min <= ey <= b.y_max for b in self.self_mask)

    def _period_ns(self) -> int:
        """The camera's observed frame period (the median of the recent ones; 0: none yet)."""
        return sorted(self._periods_ns)[len(self._periods_ns) // 2] if self._periods_ns else 0

    def wait_ns(self) -> int:
        """How long after the last cycle a missing frame's detection is overdue."""
        period = self._period_ns()
        lag = max(self._lags_ns, default=0)
        wait = max(period, self.cycle_ns) + lag + self.grace_ns
        return min(wait, max(self.max_wait_ns, self.cycle_ns + self.grace_ns))

    def detection(self, d: Detection, *, now_ns: int | None = None) -> None:
        """Hand in one detection (``now_ns``: when it arrived, on the swarm clock)."""
        source = d.source.value
        self.filt.heard_from(source, d.capture_ns)  # it looked at this frame, found or not
        masked = d.detected and self._in_self_mask(d.ex_norm, d.ey_norm)
        if masked:
            self.masked += 1
        elif d.detected:
            self.filt.add(
                source, d.capture_ns, *self.level_of(d), pan_moving=d.pan_moving, score=d.score
            )
        if self.imu_signs is not None:  # checked after the cycle (off the frame's path)
            held = d.detected and self.facing_held_dock()
            self.imu_check_held += held
            usable = d.detected and not d.pan_moving and not masked and not held
            entry = (source, d.capture_ns, d.ex_norm, d.ey_norm, self.pan_rad, usable)
            self._imu_pending.append(entry)
            if len(self._imu_pending) > _IMU_BACKLOG:  # never idle: the oldest go unchecked
                self._imu_pending = self._imu_pending[-_IMU_BACKLOG // 2 :]
                self.imu_signs.forget()
        if source not in CLOCK_SOURCES:
            return
        if now_ns is not None and now_ns >= d.capture_ns:
            self._lags_ns.append(now_ns - d.capture_ns)
        if self._last_frame_ns is not None and d.capture_ns > self._last_frame_ns:
            self._periods_ns.append(d.capture_ns - self._last_frame_ns)
        self._last_frame_ns = max(d.capture_ns, self._last_frame_ns or d.capture_ns)
        if self.last_t_ns is None or d.capture_ns > self.last_t_ns:
            self._close_at.append(d.capture_ns)

    def due(self, now_ns: int) -> list[Estimate]:
        """Close every cycle that is due at ``now_ns`` (swarm clock); their estimates, in order."""
        close_at, self._close_at = sorted(set(self._close_at)), []
        if not close_at:
            # no frames: keep the filter honest, on a timer anchored at the last cycle (or at
            # the first call, before any frame came)
            anchor = self.last_t_ns if self.last_t_ns is not None else self._anchor_ns
            if anchor is None:
                self._anchor_ns = now_ns if now_ns > 0 else None
            elif now_ns - anchor > self.wait_ns():
                close_at = [anchor + self.cycle_ns]
        out = []
        for t_ns in close_at:
            turn = None
            if self.yaw_compensation and self.last_t_ns is not None:
                turn = self.attitude.yaw_change(self.last_t_ns, t_ns)
                self.yaw_compensated += turn is not None
            out.append(self.filt.step(t_ns, yaw_change_rad=turn or 0.0))
            self.last_t_ns = t_ns
        return out
