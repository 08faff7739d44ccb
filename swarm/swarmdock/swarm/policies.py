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
from dataclasses import dataclass
from typing import Protocol

import numpy as np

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


def plan_none(
    apads: list[ApadView], requests: list[RequestView], *, until: str | None = None
) -> Plan:
    return {a.apad_id: [] for a in apads}


#: hours of predicted battery life worth one hour of travel in ``energy``'s cost
URGENCY_H_PER_TRAVEL_H = 20.0


class _Greedy:
    """The greedy pairing ``energy`` and ``mdvrp`` share, on numpy arrays: repeatedly join the
    (aPad, request) pair of least cost, with ties to the smaller aPad id, then request id (rows
    and columns sorted by id, and argmin takes the first minimum in row-major order). After a
    join only the joined aPad's row changes and the request's column leaves, so each join costs
    one row, not the whole table (50 aPads x 1200 requests is 60 000 pairs)."""

    def __init__(self, apads: list[ApadView], requests: list[RequestView], spare_wh: float):
        self.apads = sorted(apads, key=lambda a: a.apad_id)
        self.reqs = sorted(requests, key=lambda r: r.request_id)
        self.rn = np.array([r.north_m for r in self.reqs], dtype=float)
        self.re = np.array([r.east_m for r in self.reqs], dtype=float)
        self.need = np.array([r.need_wh for r in self.reqs], dtype=float)
        self.pn = np.array([a.north_m for a in self.apads], dtype=float)
        self.pe = np.array([a.east_m for a in self.apads], dtype=float)
        self.docks = np.array([a.free_docks for a in self.apads], dtype=int)
        self.energy = np.array([a.energy_wh for a in self.apads], dtype=float) - spare_wh
        self.open = np.ones(len(self.reqs), dtype=bool)
        self.cost = np.full((len(self.apads), len(self.reqs)), np.inf)

    def dist(self, i: int) -> np.ndarray:
        return np.asarray(np.hypot(self.rn - self.pn[i], self.re - self.pe[i]), dtype=float)

    def set_row(self, i: int, row: np.ndarray, feasible: np.ndarray) -> None:
        ok = feasible & self.open & (self.energy[i] >= self.need)
        self.cost[i] = np.where(ok, row, np.inf) if self.docks[i] > 0 else np.inf

    def best(self) -> tuple[int, int] | None:
        if not self.reqs or not self.apads:
            return None
        flat = int(np.argmin(self.cost))
        i, j = divmod(flat, len(self.reqs))
        return (i, j) if np.isfinite(self.cost[i, j]) else None

    def join(self, i: int, j: int, plan: Plan) -> str:
        plan[self.apads[i].apad_id].append(self.reqs[j].request_id)
        self.pn[i], self.pe[i] = self.rn[j], self.re[j]
        self.docks[i] -= 1
        self.energy[i] -= self.need[j]
        self.open[j] = False
        self.cost[:, j] = np.inf
        return self.apads[i].apad_id


def plan_energy(
    apads: list[ApadView],
    requests: list[RequestView],
    *,
    reserve_wh: float = 50.0,
    urgency: float | None = None,
    until: str | None = None,
) -> Plan:
    """``until``: stop as soon as that aPad has its first request (a broker claims only its
    own first; the rest of the plan is not needed)."""
    k = URGENCY_H_PER_TRAVEL_H if urgency is None else urgency
    plan: Plan = {a.apad_id: [] for a in apads}
    g = _Greedy(apads, requests, reserve_wh)
    # the request's predicted hours to empty, scaled down (an empty one 0, a full day ~1 h)
    slack_h = np.array([r.hours_to_empty for r in g.reqs], dtype=float) / k
    ready_h = np.array([a.busy_s for a in g.apads], dtype=float) / 3600.0
    everywhere = np.ones(len(g.reqs), dtype=bool)

    def row(i: int) -> None:  # the hours until aPad i could be there, plus the slack
        g.set_row(i, (ready_h[i] + g.dist(i) / TRANSIT_MPS / 3600) + slack_h, everywhere)

    for i in range(len(g.apads)):
        row(i)
    while (pair := g.best()) is not None:
        i, j = pair
        d = float(np.hypot(g.rn[j] - g.pn[i], g.re[j] - g.pe[i]))
        ready_h[i] += (d / TRANSIT_MPS + DOCK_S) / 3600
        if g.join(i, j, plan) == until:
            break
        row(i)
    return plan


def plan_mdvrp(
    apads: list[ApadView], requests: list[RequestView], *, until: str | None = None
) -> Plan:
    plan: Plan = {a.apad_id: [] for a in apads}
    g = _Greedy(apads, requests, 0.0)
    demand = np.array([(100.0 - 100.0 * r.battery_soc) / 4.0 for r in g.reqs], dtype=float)
    customers = demand > 0.0  # the formulation's demand; a full one is no customer

    def row(i: int) -> None:  # distance from the end of aPad i's route
        g.set_row(i, g.dist(i), customers)

    for i in range(len(g.apads)):
        row(i)
    while (pair := g.best()) is not None:
        if g.join(*pair, plan) == until:
            break
        row(pair[0])
    return plan


def plan_auction(
    apads: list[ApadView], requests: list[RequestView], *, until: str | None = None
) -> Plan:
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


class Policy(Protocol):
    def __call__(
        self, apads: list[ApadView], requests: list[RequestView], *, until: str | None = None
    ) -> Plan: ...


POLICIES: dict[str, Policy] = {
    "energy": plan_energy,
    "mdvrp": plan_mdvrp,
    "auction": plan_auction,
    "none": plan_none,
}
