"""``swarmdock fusion``: the tracking filter as a service.

Cycles follow the 10 Hz camera: each hue detection (one per frame, found or not) closes the
cycle at its frame's capture time; when hue detections stop, a timer keeps cycling every 0.1 s
so the filter predicts, discontinues and reports honestly. Network detections are added when
they arrive, replayed into the cycle of their frame.
"""

from __future__ import annotations

from swarmdock.runtime.service import Runtime, service_entry
from swarmdock.schemas import messages as m
from swarmdock.services.fusion.config import FusionSettings
from swarmdock.services.fusion.filter import (
    AttitudeHistory,
    Estimate,
    TrackingFilter,
    level_ey,
)


def track_message(rt: Runtime, est: Estimate) -> m.Track:
    return m.Track(
        **rt.stamp(est.t_ns),
        valid=est.valid,
        ex_norm=est.ex_norm,
        ey_norm=est.ey_norm,
        vx_norm_per_s=max(-100.0, min(100.0, est.vx)),
        vy_norm_per_s=max(-100.0, min(100.0, est.vy)),
        var_x=min(est.var_x, 1e6),
        var_y=min(est.var_y, 1e6),
        sources=[m.DetectionSource(s) for s in est.sources],
        consecutive_frames=est.consecutive,
        since_measurement_s=min(est.since_measurement_s, 1e6),
        reason=est.reason,
    )


def main(settings: FusionSettings, rt: Runtime) -> None:
    filt = TrackingFilter(settings.filter, turbulent=settings.condition == "turbulent")
    hue_in = rt.bus.subscribe(m.Detection, rt.keys.detection("hue"), latest_only=False)
    ir_in = rt.bus.subscribe(m.Detection, rt.keys.detection("ir"), latest_only=False)
    nn_in = rt.bus.subscribe(m.Detection, rt.keys.detection("nn"), latest_only=False)
    water_in = rt.bus.subscribe(m.WaterConditionReport, rt.keys.water_condition(), latest_only=True)
    imu_in = rt.bus.subscribe(m.ImuSample, rt.keys.imu(), latest_only=False)
    pan_in = rt.bus.subscribe(m.PanState, rt.keys.pan_state(), latest_only=True)
    pub = rt.bus.publisher(rt.keys.track(), latest_only=True)
    attitude = AttitudeHistory()
    pan_rad = 0.0
    compensated = [0]

    def ey_of(d: m.Detection) -> float:
        """The detection's ey as a level camera would have seen it (when the IMU allows)."""
        if not settings.pitch_compensation:
            return d.ey_norm
        pitch = attitude.camera_pitch(d.capture_ns, pan_rad)
        if pitch is None:
            return d.ey_norm
        compensated[0] += 1
        return level_ey(
            d.ey_norm, pitch, focal_px=settings.focal_px, up_height_px=settings.up_height_px
        )

    cycle_ns = int(settings.filter.cycle_s * 1e9)
    grace_ns = int(settings.cycle_grace_s * 1e9)
    last_t_ns: int | None = None
    while not rt.stop.is_set():
        rt.bus.wait(0.02)
        if settings.condition == "auto":
            w = water_in.latest()
            if w is not None:
                filt.turbulent = w.message.condition == m.WaterCondition.TURBULENT
        for s in imu_in.take():
            attitude.add(s.message.capture_ns, s.message.roll_rad, s.message.pitch_rad)
        got_pan = pan_in.latest()
        if got_pan is not None:
            pan_rad = got_pan.message.angle_rad
        close_at: list[int] = []
        for got in hue_in.take() + ir_in.take():
            d = got.message
            if d.detected:
                filt.add(d.source.value, d.capture_ns, d.ex_norm, ey_of(d), pan_moving=d.pan_moving)
            if last_t_ns is None or d.capture_ns > last_t_ns:
                close_at.append(d.capture_ns)
        for got in nn_in.take():
            d = got.message
            if d.detected:
                filt.add("nn", d.capture_ns, d.ex_norm, ey_of(d), pan_moving=d.pan_moving)
        now = rt.now_ns()
        if not close_at and last_t_ns is not None and now - last_t_ns > cycle_ns + grace_ns:
            close_at.append(last_t_ns + cycle_ns)  # no frames: keep the filter honest
        elif not close_at and last_t_ns is None and now > 0:
            last_t_ns = now
        for t in sorted(close_at):
            est = filt.step(t)
            last_t_ns = t
            pub.put(track_message(rt, est))
        rt.detail.update(
            filt.counts,
            valid=filt.latest().valid if filt.history else False,
            pitch_compensated=compensated[0],
        )


def entry(argv: list[str]) -> int:
    return service_entry(
        "fusion",
        FusionSettings,
        main,
        argv=argv,
        description="Tracking filter: fuses hue and network detections in an "
        "EKF at 10 Hz with the paper's heuristics.",
    )
