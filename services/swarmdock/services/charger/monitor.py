"""The charger monitor: per dock, what a shore operator needs to trust a charge. Pure.

From the dock board's readings (latch, charging flag, coil voltage and current) and the docked
aMussel's own battery report it keeps the charging edges, the energy delivered (coil V x I over
time, per docking session and in total) and raises alarms:

* ``charging_stopped``: charging fell while the latch stayed closed and the aMussel is not full;
* ``no_current``: latch closed for ``no_current_s`` with no charging or no coil current;
* ``battery_not_rising``: charging for ``rise_window_s`` and the aMussel's own battery report
  rose by less than ``min_rise``.

Over-temperature needs a temperature reading the dock boards do not send (edge/PROTOCOL.md has
no such field); it is not raised.
"""

from __future__ import annotations

from dataclasses import dataclass, field

NS = 1_000_000_000


@dataclass(frozen=True)
class MonitorParams:
    no_current_s: float = 5.0
    min_current_a: float = 0.05
    rise_window_s: float = 600.0
    min_rise: float = 0.01
    full_soc: float = 0.95


@dataclass
class DockMonitor:
    dock_index: int
    params: MonitorParams = field(default_factory=MonitorParams)
    charging: bool = False
    latched: bool = False
    amussel_id: str | None = None
    energy_wh: float = 0.0  # since the service started
    session_wh: float = 0.0  # since this docking's latch closed
    edge: str | None = None  # "rising" / "falling" on the reading that changed it
    alarms: set[str] = field(default_factory=set)
    _last_ns: int | None = None
    _power_w: float = 0.0
    _latched_ns: int | None = None
    _charging_since_ns: int | None = None
    _soc_at_start: float | None = None
    soc: float | None = None

    def reading(
        self,
        now_ns: int,
        *,
        latched: bool,
        charging: bool,
        volts: float,
        amps: float,
        amussel_id: str | None,
    ) -> None:
        if self._last_ns is not None and now_ns > self._last_ns:
            wh = self._power_w * (now_ns - self._last_ns) / NS / 3600.0
            self.energy_wh += wh
            self.session_wh += wh
        self._last_ns = now_ns
        self._power_w = volts * amps if charging else 0.0
        self.edge = None
        if charging and not self.charging:
            self.edge = "rising"
            self._charging_since_ns, self._soc_at_start = now_ns, self.soc
            self.alarms.discard("charging_stopped")
        elif self.charging and not charging:
            self.edge = "falling"
            self._charging_since_ns = None
            if latched and (self.soc is None or self.soc < self.params.full_soc):
                self.alarms.add("charging_stopped")
        if latched and not self.latched:
            self._latched_ns, self.session_wh = now_ns, 0.0
        if not latched:
            self._latched_ns = None
            self.alarms.clear()
        self.charging, self.latched, self.amussel_id = charging, latched, amussel_id
        p = self.params
        if (
            latched
            and self._latched_ns is not None
            and now_ns - self._latched_ns > p.no_current_s * NS
        ):
            if not charging or amps < p.min_current_a:
                self.alarms.add("no_current")
            else:
                self.alarms.discard("no_current")
        if charging and self._charging_since_ns is not None and self.soc is not None:
            if self._soc_at_start is None:
                self._soc_at_start = self.soc
            if now_ns - self._charging_since_ns > p.rise_window_s * NS:
                if self.soc - self._soc_at_start < p.min_rise and self.soc < p.full_soc:
                    self.alarms.add("battery_not_rising")
                else:
                    self.alarms.discard("battery_not_rising")
                    self._charging_since_ns, self._soc_at_start = now_ns, self.soc

    def battery(self, amussel_id: str, soc: float) -> None:
        """The docked aMussel's own battery report."""
        if amussel_id == self.amussel_id:
            self.soc = soc
