"""An aMussel's energy and its own decisions (when to ask for docking, what it reports), as a
pure model. The ``amussel`` service runs it for simulated aMussels; the swarm-level simulator
runs the same class in-process.

Figures are assumptions for a subCULTron-sized aMussel (no measured consumption in the paper):
a 12 Wh pack, 0.15 W average while sensing at the surface, 0.05 W sunk on the bottom, and the
wireless charger's 6 W at 75 % into the battery.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from swarmdock.schemas.messages import AMusselMode, AMusselStatus, DockingRequest


@dataclass(frozen=True)
class AMusselParams:
    capacity_wh: float = 12.0
    surface_w: float = 0.15
    sink_w: float = 0.05
    #: share of the time spent surfaced (sensing / radio), the rest sunk
    surface_duty: float = 0.6
    request_below_soc: float = 0.35
    critical_below_soc: float = 0.10
    charge_until_soc: float = 0.95
    charge_w: float = 6.0 * 0.75
    request_refresh_s: float = 600.0
    status_period_s: float = 600.0
    log_bytes_per_hour: float = 4096.0
    request_ttl_s: float = 3 * 86400.0
    #: one surface / sink cycle (surfaced the first ``surface_duty`` of it)
    cycle_s: float = 3600.0

    @property
    def mean_w(self) -> float:
        return self.surface_duty * self.surface_w + (1.0 - self.surface_duty) * self.sink_w


@dataclass
class SimAMussel:
    amussel_id: str
    north_m: float
    east_m: float
    soc: float
    params: AMusselParams = field(default_factory=AMusselParams)
    home_north_m: float = 0.0
    home_east_m: float = 0.0
    mode: AMusselMode = AMusselMode.SURFACE
    docked_to: str | None = None
    charging: bool = False
    data_backlog_bytes: float = 0.0
    request_seq: int = 0
    open_request: str | None = None
    last_request_ns: int = -(10**18)
    last_status_ns: int = -(10**18)
    critical_s: float = 0.0  # time spent below the critical level (for the benchmark)
    energy_received_wh: float = 0.0
    phase_s: float = 0.0  # where in its surface / sink cycle it starts
    clock_s: float = 0.0

    @property
    def alive(self) -> bool:
        return self.soc > 0.0

    def hours_to_empty(self) -> float:
        return min(1e5, self.soc * self.params.capacity_wh / self.params.mean_w)  # Wh / W = h

    def urgency(self) -> float:
        """1 within the hour of empty, falling to 0 at two days."""
        h = self.hours_to_empty()
        return max(0.0, min(1.0, 1.0 - math.log1p(max(0.0, h - 1.0)) / math.log1p(47.0)))

    def advance(self, dt_s: float) -> None:
        """Energy over ``dt_s``: consumption, or charging while docked with the coil on."""
        p = self.params
        if self.alive:
            self.data_backlog_bytes += p.log_bytes_per_hour * dt_s / 3600.0
        if self.docked_to is not None and self.charging:
            gain = p.charge_w * dt_s / 3600.0
            room = (1.0 - self.soc) * p.capacity_wh
            got = min(gain, room)
            self.energy_received_wh += got
            self.soc = min(1.0, self.soc + got / p.capacity_wh)
        elif self.alive:
            watts = p.surface_w if self.mode == AMusselMode.SURFACE else p.sink_w
            self.soc = max(0.0, self.soc - watts * dt_s / 3600.0 / p.capacity_wh)
        if self.soc < p.critical_below_soc:
            self.critical_s += dt_s
        self.clock_s += dt_s
        if self.docked_to is not None:
            self.mode = AMusselMode.DOCKED
        elif not self.alive or self.open_request is not None:
            # waiting to be picked up, or empty (it floats): at the surface
            self.mode = AMusselMode.SURFACE
        else:
            in_cycle = (self.clock_s + self.phase_s) % p.cycle_s
            surfaced = in_cycle < p.surface_duty * p.cycle_s
            self.mode = AMusselMode.SURFACE if surfaced else AMusselMode.SINK

    def wants_request(self, now_ns: int) -> str | None:
        """The id of a new or repeated docking request to publish now, or None."""
        if not self.alive or self.docked_to is not None:
            return None
        p = self.params
        if self.open_request is None:
            if self.soc >= p.request_below_soc:
                return None
            self.request_seq += 1
            self.open_request = f"{self.amussel_id}-r{self.request_seq}"
            self.last_request_ns = now_ns
            return self.open_request
        if now_ns - self.last_request_ns >= int(p.request_refresh_s * 1e9):
            self.last_request_ns = now_ns
            return self.open_request
        return None

    def request_ended(self, request_id: str) -> None:
        """The swarm ended this request (served, expired, cancelled): ask again when needed."""
        if self.open_request == request_id:
            self.open_request = None

    def status_due(self, now_ns: int) -> bool:
        if not self.alive and self.docked_to is None:
            return False  # an empty aMussel's radio is silent
        if self.mode == AMusselMode.SINK:
            return False  # no radio under water
        if now_ns - self.last_status_ns >= int(self.params.status_period_s * 1e9):
            self.last_status_ns = now_ns
            return True
        return False

    # --- what it says on the bus (the agent service and the swarm simulator send the same) ----
    def request_message(self, request_id: str, stamp: dict[str, Any]) -> DockingRequest:
        return DockingRequest(
            **stamp,
            request_id=request_id,
            amussel_id=self.amussel_id,
            battery_soc=round(self.soc, 5),
            north_m=self.north_m,
            east_m=self.east_m,
            data_backlog_bytes=int(self.data_backlog_bytes),
            hours_to_empty=round(self.hours_to_empty(), 3),
            urgency=round(self.urgency(), 4),
            ttl_s=self.params.request_ttl_s,
            home_north_m=self.home_north_m,
            home_east_m=self.home_east_m,
        )

    def status_message(self, stamp: dict[str, Any]) -> AMusselStatus:
        return AMusselStatus(
            **stamp,
            amussel_id=self.amussel_id,
            mode=self.mode,
            battery_soc=round(self.soc, 5),
            battery_voltage_v=round(3.3 + 0.9 * self.soc, 3),
            north_m=self.north_m,
            east_m=self.east_m,
            docked_to=self.docked_to,
            charging=self.charging,
            hours_to_empty=round(self.hours_to_empty(), 3),
            data_backlog_bytes=int(self.data_backlog_bytes),
        )
