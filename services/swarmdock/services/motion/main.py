"""``swarmdock motion``: forwards speed references to the aPad's low-level controllers, holding
zero whenever the newest command is stale or missing; relays the IMU and GPS."""

from __future__ import annotations

import contextlib
import dataclasses
import math

from pydantic import ValidationError

from swarmdock.edge.errors import EdgeError
from swarmdock.edge.interfaces import MotionDriver
from swarmdock.runtime.service import Runtime, ServiceSpec
from swarmdock.schemas import messages as m
from swarmdock.services.motion.condition import ConditionSwitch
from swarmdock.services.motion.config import MotionSettings
from swarmdock.services.motion.watchdog import CommandWatchdog


def make_driver(settings: MotionSettings, rt: Runtime) -> MotionDriver:
    if settings.driver == "sim":
        from swarmdock.edge.sim_twins import SimMotion

        return SimMotion(rt)
    from swarmdock.edge.serial_link import SerialLink, SerialMotion

    return SerialMotion(SerialLink(settings.port), clock=rt.clock)


def main(settings: MotionSettings, rt: Runtime) -> None:
    driver = make_driver(settings, rt)
    cmd_in = rt.bus.subscribe(m.VelocityCommand, rt.keys.velocity_cmd(), latest_only=True)
    imu_pub = rt.bus.publisher(rt.keys.imu(), latest_only=True)
    gps_pub = rt.bus.publisher(rt.keys.gps(), latest_only=True)
    water_pub = rt.bus.publisher(rt.keys.water_condition(), latest_only=True)
    switch = ConditionSwitch(
        settings.condition_window_s, settings.condition_high_radps, settings.condition_low_radps
    )
    period_ns = int(settings.condition_period_s * 1e9)
    last_water_ns: int | None = None
    watchdog = CommandWatchdog(settings.command_timeout_s)
    alive = rt.bus.watch_alive(rt.keys.alive_all())
    commander_seen = False
    last_reason = None
    last_imu_ns = last_gps_ns = -1
    # did the aPad move at all (the status'): the farthest fix from the first (a path's length
    # would add up the GPS's noise) and the yaw rate's magnitude integrated
    farthest_m = turned_rad = 0.0
    first_fix: tuple[float, float] | None = None
    driver.connect()
    try:
        for now_ns in rt.ticks(settings.rate_hz):
            commander_up = rt.keys.alive(settings.commander) in alive.alive()
            commander_seen = commander_seen or commander_up
            watchdog.commander_gone = (
                f"{settings.commander} service gone" if commander_seen and not commander_up else ""
            )
            got = cmd_in.latest()
            if got is not None:
                why = watchdog.offer(got.message, now_ns)
                if why:
                    rt.log.warning("refused command", extra={"fields": {"reason": why}})
                    rt.bus.counters.last_error = why
            refs, reason = watchdog.output(now_ns)
            if reason != last_reason:
                (rt.log.warning if reason else rt.log.info)(
                    "watchdog: holding zero" if reason else "watchdog: commands flowing",
                    extra={"fields": {"reason": reason}} if reason else None,
                )
                last_reason = reason
            try:
                driver.send_speed_refs(*refs)
                imu, gps = driver.imu(), driver.gps()
            except EdgeError as exc:
                rt.log.warning("motion driver error", extra={"fields": {"reason": str(exc)}})
                rt.bus.counters.last_error = str(exc)
                continue
            try:  # a reading the contract refuses is dropped with its reason, never fatal
                if imu is not None and imu.stamp_ns != last_imu_ns:
                    if 0 < imu.stamp_ns - last_imu_ns < 1_000_000_000:
                        turned_rad += abs(imu.yaw_rate_radps) * (imu.stamp_ns - last_imu_ns) * 1e-9
                    last_imu_ns = imu.stamp_ns
                    fields = {k: v for k, v in dataclasses.asdict(imu).items() if k != "stamp_ns"}
                    imu_pub.put(m.ImuSample(**rt.stamp(imu.stamp_ns), **fields))
                    changed = switch.add(
                        imu.stamp_ns * 1e-9, imu.roll_rate_radps, imu.pitch_rate_radps
                    )
                    if changed:
                        rt.log.info(
                            "water condition",
                            extra={"fields": {"condition": switch.condition.value}},
                        )
                    if (
                        changed
                        or last_water_ns is None
                        or imu.stamp_ns - last_water_ns >= period_ns
                    ):
                        last_water_ns = imu.stamp_ns
                        water_pub.put(
                            m.WaterConditionReport(
                                **rt.stamp(imu.stamp_ns),
                                condition=switch.condition,
                                level_radps=min(100.0, switch.level()),
                            )
                        )
                if gps is not None and gps.stamp_ns != last_gps_ns:
                    last_gps_ns = gps.stamp_ns
                    first_fix = first_fix or (gps.north_m, gps.east_m)
                    farthest_m = max(
                        farthest_m,
                        math.hypot(gps.north_m - first_fix[0], gps.east_m - first_fix[1]),
                    )
                    gps_pub.put(
                        m.GpsFix(
                            **rt.stamp(gps.stamp_ns),
                            north_m=gps.north_m,
                            east_m=gps.east_m,
                            std_m=gps.std_m,
                            rtk=gps.rtk,
                        )
                    )
            except ValidationError as exc:
                rt.log.warning("motion reading rejected", extra={"fields": {"reason": str(exc)}})
                rt.bus.counters.last_error = f"motion reading rejected: {exc}"
            rt.detail.update(
                watchdog_tripped=watchdog.tripped,
                refused_commands=watchdog.refused,
                farthest_from_start_m=round(farthest_m, 2),
                turned_rad=round(turned_rad, 2),
            )
    finally:
        with contextlib.suppress(EdgeError):
            driver.send_speed_refs(0.0, 0.0, 0.0)  # leave the vehicle stopped
        driver.disconnect()


SPEC = ServiceSpec(
    "motion",
    MotionSettings,
    main,
    description="Speed references to the low-level surge / sway / yaw-rate "
    "controllers behind a watchdog; IMU and GPS relay.",
)


def entry(argv: list[str]) -> int:
    return SPEC.entry(argv)
