"""Swarm schedulers: which aPad serves which docking request, in what order. Pure functions of
the swarm's state as one broker sees it. Every broker runs the same policy on its own view and
claims only what the plan gives its own aPad: no central scheduler to lose, and where two views
differ the quorum claim (``quorum.py``) still lets only one aPad have a request.

* ``energy`` (ours): urgency-weighted routing. The (aPad, request) pair of least cost is joined
  until docks or energy run out, the cost being the hours until that aPad could be there plus
  the aMussel's predicted hours to empty over ``URGENCY_H_PER_TRAVEL_H`` (empty ones first:
  their last request stands), among aPads with a free dock and the energy to fill it above a
  reserve; a charged aMussel that drifted far from its station is carried back (relocate) when
  no other request is waiting. Pure earliest-deadline-first collapses under load (it crosses the
  lagoon for the most urgent while near ones go critical); nearest-first ignores who is dying.
* ``mdvrp``: the subCULTron team's multi-depot vehicle routing, solved greedily: aPads are depots
  with four docks, low-battery aMussels customers with demand (100 - battery %) / 4; the nearest
  feasible (route end, customer) pair is joined until nothing fits.
* ``auction``: requests first come, first served; each aPad bids the time it would finish
  serving; the earliest bid wins (as Open-RMF's task dispatcher does).
* ``none``: no energy sharing at all (the baseline every other policy must beat).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

#: assumed over-water speed of an aPad in transit, m/s, and its docking manoeuvre, s
TRANSIT_MPS = 0.6
DOCK_S = 60.0


@dataclass(frozen=True, slots=True)
class ApadView:
    apad_id: str
    north_m: float
    east_m: float
    free_docks: int
    energy_wh: float  # energy this aPad may still share
    busy_s: float = 0.0  # time before it can start a new manoeuvre


@dataclass(frozen=True, slots=True)
class RequestView:
    request_id: str
    amussel_id: str
    north_m: float
    east_m: float
    battery_soc: float
    hours_to_empty: float
    created_ns: int
    need_wh: float  # energy to fill it, at the charger's efficiency


Plan = dict[str, list[str]]  # aPad id -> request ids, in the order it serves them


def _dist(a_n: float, a_e: float, b_n: float, b_e: float) -> float:
    return math.hypot(a_n - b_n, a_e - b_e)


def plan_none(apads: list[ApadView], requests: list[RequestView]) -> Plan:
    return {a.apad_id: [] for a in apads}


#: hours of predicted battery life worth one hour of travel in ``energy``'s cost
URGENCY_H_PER_TRAVEL_H = 20.0


def plan_energy(
    apads: list[ApadView],
    requests: list[RequestView],
    *,
    reserve_wh: float = 50.0,
    urgency: float | None = None,
) -> Plan:
    k = URGENCY_H_PER_TRAVEL_H if urgency is None else urgency
    plan: Plan = {a.apad_id: [] for a in apads}
    pos = {a.apad_id: (a.north_m, a.east_m) for a in apads}
    ready_h = {a.apad_id: a.busy_s / 3600.0 for a in apads}
    docks = {a.apad_id: a.free_docks for a in apads}
    energy = {a.apad_id: a.energy_wh - reserve_wh for a in apads}
    left = {r.request_id: r for r in requests}
    while left:
        # the (aPad, request) pair of least cost: the hours until the aPad is there, plus the
        # request's predicted hours to empty scaled down (an empty one 0, a full day ~1 h)
        best: tuple[float, str, str] | None = None
        for a in apads:
            if docks[a.apad_id] <= 0:
                continue
            n, e = pos[a.apad_id]
            for r in left.values():
                if energy[a.apad_id] < r.need_wh:
                    continue
                arrive_h = (
                    ready_h[a.apad_id] + _dist(n, e, r.north_m, r.east_m) / TRANSIT_MPS / 3600
                )
                cost = arrive_h + r.hours_to_empty / k
                if best is None or (cost, a.apad_id, r.request_id) < best:
                    best = (cost, a.apad_id, r.request_id)
        if best is None:
            break
        _c, who, rid = best
        r = left.pop(rid)
        n, e = pos[who]
        ready_h[who] += (_dist(n, e, r.north_m, r.east_m) / TRANSIT_MPS + DOCK_S) / 3600
        pos[who] = (r.north_m, r.east_m)
        plan[who].append(rid)
        docks[who] -= 1
        energy[who] -= r.need_wh
    return plan


def plan_mdvrp(apads: list[ApadView], requests: list[RequestView]) -> Plan:
    plan: Plan = {a.apad_id: [] for a in apads}
    end = {a.apad_id: (a.north_m, a.east_m) for a in apads}
    docks = {a.apad_id: a.free_docks for a in apads}
    energy = {a.apad_id: a.energy_wh for a in apads}
    left = {r.request_id: r for r in requests}
    while left:
        best: tuple[float, str, str] | None = None
        for a in apads:
            if docks[a.apad_id] <= 0:
                continue
            n, e = end[a.apad_id]
            for r in left.values():
                demand = (100.0 - 100.0 * r.battery_soc) / 4.0  # the formulation's demand
                if energy[a.apad_id] < r.need_wh or demand <= 0.0:
                    continue
                d = _dist(n, e, r.north_m, r.east_m)
                if best is None or (d, a.apad_id, r.request_id) < best:
                    best = (d, a.apad_id, r.request_id)
        if best is None:
            break
        _d, who, rid = best
        r = left.pop(rid)
        plan[who].append(rid)
        end[who] = (r.north_m, r.east_m)
        docks[who] -= 1
        energy[who] -= r.need_wh
    return plan


def plan_auction(apads: list[ApadView], requests: list[RequestView]) -> Plan:
    plan: Plan = {a.apad_id: [] for a in apads}
    pos = {a.apad_id: (a.north_m, a.east_m) for a in apads}
    ready_s = {a.apad_id: a.busy_s for a in apads}
    docks = {a.apad_id: a.free_docks for a in apads}
    energy = {a.apad_id: a.energy_wh for a in apads}
    for r in sorted(requests, key=lambda r: (r.created_ns, r.request_id)):
        bids = []
        for a in apads:
            if docks[a.apad_id] <= 0 or energy[a.apad_id] < r.need_wh:
                continue
            n, e = pos[a.apad_id]
            finish = ready_s[a.apad_id] + _dist(n, e, r.north_m, r.east_m) / TRANSIT_MPS + DOCK_S
            bids.append((finish, a.apad_id))
        if not bids:
            continue
        finish, who = min(bids)
        plan[who].append(r.request_id)
        pos[who] = (r.north_m, r.east_m)
        ready_s[who] = finish
        docks[who] -= 1
        energy[who] -= r.need_wh
    return plan


POLICIES: dict[str, Callable[[list[ApadView], list[RequestView]], Plan]] = {
    "energy": plan_energy,
    "mdvrp": plan_mdvrp,
    "auction": plan_auction,
    "none": plan_none,
}
