"""The swarm-level simulator's world: several aPads and many aMussels in one lagoon, the docking
manoeuvre replaced by a model fitted to the docking benchmark (``DockingModel.from_mc``). Pure
and seeded (numpy's PCG64): the same seed and the same commands give the same world.

It stands in, for every aPad, for what the broker talks to on a real vehicle: the docking
service's mission API (dock / goto / undock / abort), its docking events, the dock boards'
charge status and the GPS. The aMussels' own decisions are :class:`SimAMussel`'s.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from swarmdock.schemas.messages import AMusselMode, DockingAction, DockingEventKind
from swarmdock.schemas.vehicle import DOCK_COUNT
from swarmdock.swarm.amussel_model import AMusselParams, SimAMussel

TRANSIT_MPS = 0.6  # aPad cruise over water
#: the aPad's own battery (assumptions, as the broker's defaults): what it may share, what its
#: solar panels add on average, and what its thrusters draw in transit
APAD_BATTERY_WH = 400.0
APAD_SOLAR_W = 8.0
APAD_PROPULSION_W = 25.0
MANOEUVRE_START_M = 10.0  # the visual docking takes over this close (the benchmark's range)
COIL_V = 12.0
CHARGER_EFFICIENCY = 0.75


@dataclass(frozen=True)
class DockingModel:
    """Duration of the final visual-servoing manoeuvre from ``MANOEUVRE_START_M`` and its success
    probability, from the docking Monte Carlo (``swarmdock bench docking --json``)."""

    base_s: float = 12.0
    per_m_s: float = 3.6
    spread: float = 0.25  # lognormal sigma of the duration
    success: float = 0.926

    @classmethod
    def from_mc(cls, path: Path) -> DockingModel:
        """Least-squares line through the bands' (mid distance, median time), and the success
        rate's Wilson 95 % lower bound (a pessimistic fit: 48 / 48 gives 0.926, not 1)."""
        doc = json.loads(path.read_text())
        bands = [b for b in doc["bands"] if b.get("median_time_to_dock_s") is not None]
        x = np.array([(b["min_distance_m"] + b["max_distance_m"]) / 2 for b in bands])
        y = np.array([b["median_time_to_dock_s"] for b in bands])
        slope, intercept = np.polyfit(x, y, 1)
        n, k, z = doc["trials"], doc["successes"], 1.96
        p = k / n
        lower = (p + z * z / (2 * n) - z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))) / (
            1 + z * z / n
        )
        return cls(base_s=float(intercept), per_m_s=float(slope), success=float(lower))

    def sample(self, rng: np.random.Generator, distance_m: float) -> tuple[float, bool]:
        median = max(5.0, self.base_s + self.per_m_s * distance_m)
        return float(median * rng.lognormal(0.0, self.spread)), bool(rng.random() < self.success)


@dataclass
class Job:
    kind: DockingAction
    amussel_id: str | None = None
    dock_index: int | None = None
    target: tuple[float, float] | None = None
    manoeuvre_left_s: float | None = None
    will_succeed: bool = True


@dataclass
class ApadBody:
    apad_id: str
    north_m: float
    east_m: float
    docks: list[str | None] = field(default_factory=lambda: [None] * DOCK_COUNT)
    job: Job | None = None
    travelled_m: float = 0.0
    energy_wh: float = APAD_BATTERY_WH
    #: hours spent with an empty battery (stranded: no thrust, no charging)
    empty_s: float = 0.0


@dataclass(frozen=True)
class WorldEvent:
    apad_id: str
    kind: DockingEventKind
    amussel_id: str | None
    dock_index: int | None
    message: str = ""


class SwarmWorld:
    def __init__(
        self,
        apad_ids: list[str],
        amussel_count: int,
        *,
        seed: int,
        area_m: float = 1500.0,
        docking: DockingModel | None = None,
        params: AMusselParams | None = None,
        current_mps: float = 0.01,
    ) -> None:
        self.rng = np.random.Generator(np.random.PCG64(seed))
        self.area_m = area_m
        self.docking = docking or DockingModel()
        self.current_mps = current_mps
        self.params = params or AMusselParams()
        self.apads = {
            a: ApadBody(a, float(n), float(e))
            for a, n, e in zip(
                apad_ids,
                self.rng.uniform(0.3, 0.7, len(apad_ids)) * area_m,
                self.rng.uniform(0.3, 0.7, len(apad_ids)) * area_m,
                strict=True,
            )
        }
        self.amussels: dict[str, SimAMussel] = {}
        for i in range(amussel_count):
            n, e = (float(v) for v in self.rng.uniform(0.0, area_m, 2))
            aid = f"amussel{i + 1}"
            self.amussels[aid] = SimAMussel(
                aid,
                n,
                e,
                soc=float(self.rng.uniform(0.2, 1.0)),
                params=self.params,
                home_north_m=n,
                home_east_m=e,
                phase_s=float(self.rng.uniform(0.0, self.params.cycle_s)),
            )
        self.t_s = 0.0
        #: a second dock command for an aMussel another aPad is already going for (the
        #: actuator-level evidence of a double claim)
        self.double_dock_commands = 0
        self.energy_moved_wh = 0.0

    # --- the mission API of each aPad -------------------------------------------------------
    def command(
        self,
        apad_id: str,
        action: DockingAction,
        *,
        amussel_id: str | None = None,
        dock_index: int | None = None,
        target: tuple[float, float] | None = None,
    ) -> tuple[bool, str]:
        a = self.apads.get(apad_id)
        if a is None:
            return False, f"no aPad {apad_id} in this world"
        if action == DockingAction.DOCK:
            if a.job is not None:
                return False, f"busy with {a.job.kind.value}"
            if amussel_id not in self.amussels or dock_index is None:
                return False, "dock needs a known aMussel and a dock"
            if a.docks[dock_index] is not None:
                return False, f"dock {dock_index} holds {a.docks[dock_index]}"
            mussel = self.amussels[amussel_id]
            if mussel.docked_to is not None:
                return False, f"{amussel_id} is already docked to {mussel.docked_to}"
            for other in self.apads.values():
                if other.job is not None and other.job.amussel_id == amussel_id:
                    self.double_dock_commands += 1
            a.job = Job(DockingAction.DOCK, amussel_id, dock_index)
            return True, "docking"
        if action == DockingAction.GOTO:
            if a.job is not None:
                return False, f"busy with {a.job.kind.value}"
            if target is None:
                return False, "goto needs a target"
            a.job = Job(DockingAction.GOTO, target=target)
            return True, "going"
        if action == DockingAction.UNDOCK:
            if dock_index is None or a.docks[dock_index] is None:
                return False, f"dock {dock_index} is empty"
            mussel = self.amussels[str(a.docks[dock_index])]
            mussel.docked_to = None
            mussel.charging = False
            mussel.north_m, mussel.east_m = a.north_m, a.east_m
            a.docks[dock_index] = None
            return True, "undocked"
        if action == DockingAction.ABORT:
            a.job = None
            return True, "aborted"
        return False, f"{action.value} is not simulated at the swarm level"

    # --- time -------------------------------------------------------------------------------
    def advance(self, dt_s: float) -> list[WorldEvent]:
        events: list[WorldEvent] = []
        self.t_s += dt_s
        # drift: one slow random current per step for the whole lagoon plus each one's own
        drift = self.rng.normal(0.0, self.current_mps, (len(self.amussels), 2)) * dt_s
        for a in self.apads.values():  # solar in, first
            a.energy_wh = min(APAD_BATTERY_WH, a.energy_wh + APAD_SOLAR_W * dt_s / 3600.0)
        for mussel, (dn, de) in zip(self.amussels.values(), drift, strict=True):
            if mussel.docked_to is None:
                mussel.north_m = float(np.clip(mussel.north_m + dn, 0.0, self.area_m))
                mussel.east_m = float(np.clip(mussel.east_m + de, 0.0, self.area_m))
            before = mussel.soc
            host = self.apads.get(mussel.docked_to) if mussel.docked_to else None
            mussel.charging = host is not None and mussel.soc < 1.0 and host.energy_wh > 0.0
            mussel.advance(dt_s)
            if host is not None and mussel.soc > before:
                got_wh = (mussel.soc - before) * mussel.params.capacity_wh
                self.energy_moved_wh += got_wh
                host.energy_wh = max(0.0, host.energy_wh - got_wh / CHARGER_EFFICIENCY)
        for a in self.apads.values():
            events.extend(self._advance_apad(a, dt_s))
            for d in a.docks:
                if d is not None:
                    m = self.amussels[d]
                    m.north_m, m.east_m = a.north_m, a.east_m
        return events

    def _advance_apad(self, a: ApadBody, dt_s: float) -> list[WorldEvent]:
        job = a.job
        if job is None:
            return []
        if job.kind == DockingAction.GOTO and job.target is not None:
            if self._move(a, job.target, dt_s, stop_at_m=1.0):
                a.job = None
                return [WorldEvent(a.apad_id, DockingEventKind.ARRIVED, None, None)]
            return []
        mussel = self.amussels[str(job.amussel_id)]
        if job.manoeuvre_left_s is None:
            if mussel.docked_to is not None:
                a.job = None
                return [
                    WorldEvent(
                        a.apad_id,
                        DockingEventKind.ATTEMPT_FAILED,
                        mussel.amussel_id,
                        job.dock_index,
                        f"{mussel.amussel_id} docked elsewhere",
                    )
                ]
            near = self._move(a, (mussel.north_m, mussel.east_m), dt_s, stop_at_m=MANOEUVRE_START_M)
            if near and mussel.mode != AMusselMode.SINK:  # the camera needs it at the surface
                job.manoeuvre_left_s, job.will_succeed = self.docking.sample(
                    self.rng, MANOEUVRE_START_M
                )
            return []
        job.manoeuvre_left_s -= dt_s
        if job.manoeuvre_left_s > 0:
            return []
        a.job = None
        if not job.will_succeed or mussel.docked_to is not None:
            return [
                WorldEvent(
                    a.apad_id,
                    DockingEventKind.ATTEMPT_FAILED,
                    mussel.amussel_id,
                    job.dock_index,
                    "grasp failed",
                )
            ]
        assert job.dock_index is not None
        a.docks[job.dock_index] = mussel.amussel_id
        mussel.docked_to = a.apad_id
        mussel.charging = mussel.soc < 1.0  # the coil comes on with the latch
        mussel.north_m, mussel.east_m = a.north_m, a.east_m
        return [WorldEvent(a.apad_id, DockingEventKind.DOCKED, mussel.amussel_id, job.dock_index)]

    def _move(
        self, a: ApadBody, target: tuple[float, float], dt_s: float, *, stop_at_m: float
    ) -> bool:
        dn, de = target[0] - a.north_m, target[1] - a.east_m
        dist = math.hypot(dn, de)
        if dist <= stop_at_m:
            return True
        if a.energy_wh <= 0.0:
            a.empty_s += dt_s
            return False  # stranded until the sun gives it something
        a.energy_wh = max(0.0, a.energy_wh - APAD_PROPULSION_W * dt_s / 3600.0)
        step = min(TRANSIT_MPS * dt_s, dist - stop_at_m * 0.5)
        a.north_m += dn / dist * step
        a.east_m += de / dist * step
        a.travelled_m += step
        return math.hypot(target[0] - a.north_m, target[1] - a.east_m) <= stop_at_m

    def coil(self, apad_id: str, dock_index: int) -> tuple[bool, float, float, str | None]:
        """(charging, coil V, coil A, aMussel id) of one dock."""
        aid = self.apads[apad_id].docks[dock_index]
        if aid is None:
            return False, 0.0, 0.0, None
        mussel = self.amussels[aid]
        if not mussel.charging:
            return False, 0.0, 0.0, aid
        p_in = mussel.params.charge_w / CHARGER_EFFICIENCY
        return True, COIL_V, p_in / COIL_V, aid
