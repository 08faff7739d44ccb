"""``swarmdock fusion``: the tracking filter as a service.

The cycling (which detection closes a cycle, the timer when frames stop, the wave-pitch
undo) is the pure :class:`~swarmdock.services.fusion.cycle.FusionCycler`; this module only moves
messages between it and the bus.
"""

from __future__ import annotations

import time

from swarmdock.runtime.service import Runtime, ServiceSpec
from swarmdock.schemas import messages as m
from swarmdock.services.fusion.config import FusionSettings, make_cycler
from swarmdock.services.fusion.filter import Estimate
from swarmdock.services.fusion.imu_signs import VerdictNews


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
    cycler = make_cycler(settings)
    filt = cycler.filt
    bus, k = rt.bus, rt.keys
    detections_in = [
        bus.subscribe(m.Detection, k.detection(source), latest_only=False)
        for source in ("hue", "ir", "nn")  # the frame-clock sources first
    ]
    # detections make a cycle; the rest is read with them
    water_in = bus.subscribe(
        m.WaterConditionReport, k.water_condition(), latest_only=True, wakes=False
    )
    imu_in = bus.subscribe(m.ImuSample, k.imu(), latest_only=False, wakes=False)
    pan_in = bus.subscribe(m.PanState, k.pan_state(), latest_only=True, wakes=False)
    # which docks hold an aMussel: the camera facing one sees it move with the aPad
    charge_in = bus.subscribe(m.ChargeStatus, k.charge_status_all(), latest_only=False, wakes=False)
    holding: dict[int, bool] = {}
    pub = bus.publisher(k.track(), latest_only=True, local_first=True)
    warned_at = -1e9
    imu_news = VerdictNews()
    valid_cycles = 0  # track cycles docking could steer by (the status': tracking at all?)
    while not rt.stop.is_set():
        if not bus.wait(0.02):  # idle: the IMU's sign check, off the frame -> command path
            cycler.check_imu()
        now_ns = rt.now_ns()
        water = water_in.latest()
        if water is not None and settings.condition == "auto":
            cycler.set_condition(water.message.condition)
        for s in imu_in.take():
            if (
                not cycler.imu(
                    s.message.capture_ns,
                    roll_rad=s.message.roll_rad,
                    pitch_rad=s.message.pitch_rad,
                    yaw_rate_radps=s.message.yaw_rate_radps,
                )
                and time.monotonic() - warned_at > 5.0
            ):  # one line per 5 s of a bad IMU
                warned_at = time.monotonic()
                rt.log.warning(
                    f"IMU sample from {s.message.sender_id} left out: yaw rate "
                    f"{s.message.yaw_rate_radps:+.2f} rad/s is beyond max_yaw_rate_radps="
                    f"{settings.max_yaw_rate_radps} ({cycler.imu_implausible} so far)"
                )
        pan = pan_in.latest()
        if pan is not None:
            cycler.pan(pan.message.angle_rad)
        charge = charge_in.take()
        for c in charge:
            holding[c.message.dock_index] = c.message.latch != m.LatchState.OPEN
        if charge:
            cycler.docks_holding(d for d, held in holding.items() if held)
        for inbox in detections_in:
            for got in inbox.take():
                cycler.detection(got.message, now_ns=now_ns)
        for est in cycler.due(rt.now_ns()):
            pub.put(track_message(rt, est))
            valid_cycles += est.valid
        rt.detail.update(
            filt.counts,
            valid=filt.latest().valid if filt.history else False,
            valid_cycles=valid_cycles,
            pitch_compensated=cycler.compensated,
            yaw_compensated=cycler.yaw_compensated,
            imu_implausible=cycler.imu_implausible,
            self_masked=cycler.masked,
            imu_check_held=cycler.imu_check_held,
            scatter=filt.scatter_report(),
        )
        if cycler.imu_signs is not None:
            check = rt.detail["imu_check"] = cycler.imu_signs.report()
            news = imu_news.update(check)
            if news is not None:
                (rt.log.warning if news[0] else rt.log.info)(news[1])


SPEC = ServiceSpec(
    "fusion",
    FusionSettings,
    main,
    description="Tracking filter: fuses hue and network detections in an "
    "EKF at 10 Hz with the paper's heuristics.",
)


def entry(argv: list[str]) -> int:
    return SPEC.entry(argv)
