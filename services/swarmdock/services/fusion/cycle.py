"""When the tracking filter closes a cycle, and what goes into it (pure: no bus, no clock).

Cycles follow the 10 Hz camera: each hue (or IR) detection, found or not, closes the cycle at its
frame's capture time; when those stop, a cycle is closed every ``cycle_s`` once ``cycle_s +
grace_s`` have passed on the clock without one, so the filter predicts, discontinues and reports
honestly. Network detections only add measurements (replayed into the cycle of their frame).
Before fusing, the camera's wave pitch (from the IMU at each frame's capture time) is undone.
"""

from __future__ import annotations

from swarmdock.schemas.messages import Detection, WaterCondition
from swarmdock.services.fusion.filter import AttitudeHistory, Estimate, TrackingFilter, level_ey

#: the detector sources whose frames set the cycle (the network is late and sparser)
CLOCK_SOURCES = frozenset({"hue", "ir"})


class FusionCycler:
    def __init__(
        self,
        filt: TrackingFilter,
        *,
        grace_s: float,
        pitch_compensation: bool,
        focal_px: float,
        up_height_px: float,
    ) -> None:
        self.filt = filt
        self.cycle_ns = int(filt.params.cycle_s * 1e9)
        self.grace_ns = int(grace_s * 1e9)
        self.pitch_compensation = pitch_compensation
        self.focal_px, self.up_height_px = focal_px, up_height_px
        self.attitude = AttitudeHistory()
        self.pan_rad = 0.0
        self.compensated = 0
        self.last_t_ns: int | None = None
        self._close_at: list[int] = []

    def set_condition(self, condition: WaterCondition) -> None:
        self.filt.turbulent = condition == WaterCondition.TURBULENT

    def imu(self, capture_ns: int, *, roll_rad: float, pitch_rad: float) -> None:
        self.attitude.add(capture_ns, roll_rad, pitch_rad)

    def pan(self, angle_rad: float) -> None:
        self.pan_rad = angle_rad

    def ey_of(self, d: Detection) -> float:
        """The detection's ey as a level camera would have seen it (when the IMU allows)."""
        if not self.pitch_compensation:
            return d.ey_norm
        pitch = self.attitude.camera_pitch(d.capture_ns, self.pan_rad)
        if pitch is None:
            return d.ey_norm
        self.compensated += 1
        return level_ey(d.ey_norm, pitch, focal_px=self.focal_px, up_height_px=self.up_height_px)

    def detection(self, d: Detection) -> None:
        source = d.source.value
        if d.detected:
            self.filt.add(source, d.capture_ns, d.ex_norm, self.ey_of(d), pan_moving=d.pan_moving)
        if source in CLOCK_SOURCES and (self.last_t_ns is None or d.capture_ns > self.last_t_ns):
            self._close_at.append(d.capture_ns)

    def due(self, now_ns: int) -> list[Estimate]:
        """Close every cycle that is due at ``now_ns`` (swarm clock); their estimates, in order."""
        close_at, self._close_at = sorted(set(self._close_at)), []
        if not close_at and self.last_t_ns is not None:
            if now_ns - self.last_t_ns > self.cycle_ns + self.grace_ns:
                close_at = [self.last_t_ns + self.cycle_ns]  # no frames: keep the filter honest
        elif not close_at and self.last_t_ns is None and now_ns > 0:
            self.last_t_ns = now_ns
        out = []
        for t_ns in close_at:
            out.append(self.filt.step(t_ns))
            self.last_t_ns = t_ns
        return out
