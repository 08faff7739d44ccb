"""``swarmdock charger``: moves latches on command and publishes each dock's charge status."""

from __future__ import annotations

from pydantic import ValidationError

from swarmdock.edge.errors import EdgeError
from swarmdock.edge.interfaces import DockBoards
from swarmdock.runtime.service import Runtime, ServiceSpec
from swarmdock.schemas import messages as m
from swarmdock.schemas.keys import dock_from_key
from swarmdock.schemas.vehicle import DOCK_COUNT, DOCK_INDICES
from swarmdock.services.charger.config import ChargerSettings
from swarmdock.services.charger.monitor import DockMonitor


def make_boards(settings: ChargerSettings, rt: Runtime) -> DockBoards:
    if settings.driver == "sim":
        from swarmdock.edge.sim_twins import SimDockBoards

        return SimDockBoards(rt)
    from swarmdock.edge.serial_link import SerialDockBoards, SerialLink

    return SerialDockBoards(SerialLink(settings.port), clock=rt.clock)


def main(settings: ChargerSettings, rt: Runtime) -> None:
    boards = make_boards(settings, rt)
    latch_in = rt.bus.subscribe(m.LatchCommand, rt.keys.latch_cmd_all(), latest_only=False)
    pubs = [rt.bus.publisher(rt.keys.charge_status(i), latest_only=True) for i in DOCK_INDICES]
    energy_pubs = [rt.bus.publisher(rt.keys.dock_energy(i), latest_only=True) for i in DOCK_INDICES]
    mussels_in = rt.bus.subscribe(m.AMusselStatus, rt.keys.amussel_status_all(), latest_only=False)
    monitors = [DockMonitor(i) for i in DOCK_INDICES]
    last_stamp = [-1] * DOCK_COUNT
    boards.connect()
    try:
        for _now in rt.ticks(settings.rate_hz):
            for cmd in latch_in.take():
                c = cmd.message
                if dock_from_key(cmd.key) != c.dock_index:
                    rt.log.warning(
                        "latch command key and body disagree",
                        extra={"fields": {"key": cmd.key, "dock": c.dock_index}},
                    )
                    continue
                try:
                    boards.set_latch(c.dock_index, c.action == m.LatchAction.CLOSE)
                    rt.log.info(
                        "latch", extra={"fields": {"dock": c.dock_index, "action": c.action.value}}
                    )
                except EdgeError as exc:
                    rt.log.warning("latch command failed", extra={"fields": {"reason": str(exc)}})
            for got in mussels_in.take():
                for mon in monitors:
                    mon.battery(got.message.amussel_id, got.message.battery_soc)
            for i in DOCK_INDICES:
                try:
                    r = boards.reading(i)
                except EdgeError as exc:
                    rt.log.warning(
                        "dock board read failed", extra={"fields": {"dock": i, "reason": str(exc)}}
                    )
                    rt.bus.counters.last_error = f"dock {i}: {exc}"
                    continue
                if r is None or r.stamp_ns == last_stamp[i]:
                    continue
                last_stamp[i] = r.stamp_ns
                try:  # a reading the contract refuses is dropped with its reason, never fatal
                    pubs[i].put(
                        m.ChargeStatus(
                            **rt.stamp(r.stamp_ns),
                            dock_index=i,
                            latch=r.latch,
                            charging=r.charging,
                            coil_voltage_v=r.coil_voltage_v,
                            coil_current_a=r.coil_current_a,
                            amussel_id=r.amussel_id,
                        )
                    )
                    mon = monitors[i]
                    mon.reading(
                        r.stamp_ns,
                        latched=r.latch == m.LatchState.CLOSED,
                        charging=r.charging,
                        volts=r.coil_voltage_v,
                        amps=r.coil_current_a,
                        amussel_id=r.amussel_id,
                    )
                    energy_pubs[i].put(
                        m.DockEnergy(
                            **rt.stamp(r.stamp_ns),
                            dock_index=i,
                            charging=mon.charging,
                            latched=mon.latched,
                            edge=mon.edge,  # type: ignore[arg-type]
                            power_w=round(r.coil_voltage_v * r.coil_current_a, 4)
                            if r.charging
                            else 0.0,
                            energy_wh=round(mon.energy_wh, 6),
                            session_energy_wh=round(mon.session_wh, 6),
                            amussel_id=mon.amussel_id,
                            amussel_soc=mon.soc,
                            alarms=sorted(mon.alarms),  # type: ignore[arg-type]
                        )
                    )
                    if mon.edge is not None or mon.alarms:
                        rt.detail[f"dock{i}"] = {
                            "energy_wh": round(mon.energy_wh, 4),
                            "alarms": sorted(mon.alarms),
                        }
                except ValidationError as exc:
                    rt.log.warning(
                        "dock reading rejected", extra={"fields": {"dock": i, "reason": str(exc)}}
                    )
                    rt.bus.counters.last_error = f"dock {i} reading rejected: {exc}"
    finally:
        boards.disconnect()


SPEC = ServiceSpec(
    "charger",
    ChargerSettings,
    main,
    description="Dock boards: latch commands and per-dock charging status.",
)


def entry(argv: list[str]) -> int:
    return SPEC.entry(argv)
