"""The charger monitor: charging edges, energy delivered, and its alarms."""

from __future__ import annotations

from swarmdock.services.charger.monitor import DockMonitor, MonitorParams

S = 1_000_000_000


def test_energy_is_coil_power_over_time_and_edges_are_reported() -> None:
    mon = DockMonitor(0)
    mon.reading(0, latched=True, charging=False, volts=0, amps=0, amussel_id="amussel1")
    mon.reading(1 * S, latched=True, charging=True, volts=12.0, amps=0.5, amussel_id="amussel1")
    assert mon.edge == "rising"
    for t in range(2, 3602):
        mon.reading(t * S, latched=True, charging=True, volts=12.0, amps=0.5, amussel_id="amussel1")
    assert mon.edge is None
    assert abs(mon.energy_wh - 6.0) < 0.01 and abs(mon.session_wh - 6.0) < 0.01  # 6 W for 1 h
    mon.battery("amussel1", 0.97)
    mon.reading(3602 * S, latched=True, charging=False, volts=0, amps=0, amussel_id="amussel1")
    assert mon.edge == "falling" and "charging_stopped" not in mon.alarms  # it was full


def test_alarms_charging_stopped_no_current_and_a_battery_that_does_not_rise() -> None:
    p = MonitorParams(no_current_s=5, rise_window_s=60, min_rise=0.01)
    mon = DockMonitor(1, p)
    mon.battery("amussel2", 0.3)
    mon.reading(0, latched=True, charging=False, volts=0, amps=0, amussel_id="amussel2")
    mon.battery("amussel2", 0.3)
    mon.reading(6 * S, latched=True, charging=False, volts=0, amps=0, amussel_id="amussel2")
    assert mon.alarms == {"no_current"}
    mon.reading(7 * S, latched=True, charging=True, volts=12, amps=0.5, amussel_id="amussel2")
    mon.reading(8 * S, latched=True, charging=True, volts=12, amps=0.5, amussel_id="amussel2")
    assert "no_current" not in mon.alarms
    mon.battery("amussel2", 0.302)  # barely moves
    mon.reading(80 * S, latched=True, charging=True, volts=12, amps=0.5, amussel_id="amussel2")
    assert "battery_not_rising" in mon.alarms
    mon.reading(81 * S, latched=True, charging=False, volts=0, amps=0, amussel_id="amussel2")
    assert "charging_stopped" in mon.alarms
    mon.reading(82 * S, latched=False, charging=False, volts=0, amps=0, amussel_id=None)
    assert mon.alarms == set()  # released: nothing to watch


def test_a_rising_battery_raises_no_alarm() -> None:
    mon = DockMonitor(2, MonitorParams(rise_window_s=60))
    mon.battery("amussel3", 0.3)
    mon.reading(0, latched=True, charging=True, volts=12, amps=0.5, amussel_id="amussel3")
    for k in range(1, 5):
        mon.battery("amussel3", 0.3 + 0.05 * k)
        mon.reading(
            k * 61 * S, latched=True, charging=True, volts=12, amps=0.5, amussel_id="amussel3"
        )
    assert mon.alarms == set()
