"""``swarmdock broker``: one per aPad (optionally one on shore). It keeps the swarm's request
table, votes in the quorum that grants claims, claims for its own aPad what the scheduling policy
gives it, drives its aPad through each claimed request with the docking service's mission API
(dock, goto, undock), publishes every transition, and stores the data logs of aMussels docked
here exactly once. The design and its failure cases: docs/swarm.md.
"""

from __future__ import annotations

import math
import random
import time
import zlib
from dataclasses import dataclass, field
from typing import Any

from pydantic import ValidationError

from swarmdock.runtime.bus import Bus, DeferredQueries
from swarmdock.runtime.errors import BusError
from swarmdock.runtime.service import Runtime, ServiceSpec
from swarmdock.schemas import messages as m
from swarmdock.schemas.codec import decode
from swarmdock.schemas.errors import DecodeError
from swarmdock.schemas.vehicle import DOCK_INDICES
from swarmdock.swarm import datalog, quorum
from swarmdock.swarm.broker.config import BrokerSettings
from swarmdock.swarm.ledger import Ledger
from swarmdock.swarm.policies import POLICIES, ApadView, RequestView
from swarmdock.swarm.registry import ACTIVE_STATES, Registry

NS = 1_000_000_000
#: the longest an undock takes before this broker claims again without its UNDOCKED event
UNDOCK_WAIT_S = 60.0
#: after a restart mid-approach, wait this long for the docking service's own events before
#: taking the dock board's word that the docking finished while the broker was down
RESTORED_GRACE_S = 10.0
#: statuses an aMussel or a dock board sent before an undock can arrive after it: what is
#: heard this soon after letting an aMussel go is no proof that it is still latched here
LET_GO_SETTLE_S = 2.0
#: a docked or charging request whose aMussel every fresh status places outside its dock for
#: this long has lost it (it slipped out, or it was never latched): failed, back to the swarm
LEFT_DOCK_S = 10.0
#: a status older than this says nothing of where an aMussel is now
FRESH_S = 5.0
#: how near the aPad drives to an aMussel before docking it, after another was caught instead
CLOSE_IN_M = 2.0
#: an aMussel caught instead of the one asked for, whose own request another aPad holds, stays
#: latched this long for its request to come free (that aPad, sent for it, catches another):
#: two aPads that each caught the other's aMussel swapped targets forever before
HOLD_FOR_ADOPTION_S = 60.0
#: how often to look for stored logs the shore has not acknowledged, and how many to send at once
FORWARD_SCAN_S = 5.0
FORWARD_AT_ONCE = 2


@dataclass
class Held:
    """A request this aPad holds the claim on, and where its work stands."""

    lease: quorum.Lease
    amussel_id: str
    state: m.RequestState
    dock_index: int | None
    since_ns: int
    relocate_to: tuple[float, float] | None = None
    energy_wh: float = 0.0
    finishing: bool = False
    #: driving to the aMussel (GOTO) before the docking manoeuvre proper
    driving: bool = False
    #: restored from SQLite in the middle of an approach, at this time (None: not restored)
    restored_ns: int | None = None
    lapsed: bool = False  # the lease ran out while the aMussel is latched here
    #: when it was found latched (None: restored or not yet): statuses heard later count
    docked_ns: int | None = None
    #: since when every fresh status has placed the aMussel outside its dock
    gone_since_ns: int | None = None


@dataclass
class Stats:
    claims_won: int = 0
    claims_refused: int = 0
    claim_round_ms: list[float] = field(default_factory=list)
    leases_lapsed: int = 0
    chunks_stored: int = 0
    chunks_duplicate: int = 0
    chunks_refused: int = 0
    logs_forwarded: int = 0
    forward_resends: int = 0
    #: (acquired, lost) on the clock of this process, for the no-overlap tests
    hold_intervals: list[tuple[str, int, int | None]] = field(default_factory=list)


class Broker:
    def __init__(self, settings: BrokerSettings, rt: Runtime, ledger: Ledger) -> None:
        self.s = settings
        self.rt = rt
        self.me = settings.vehicle_id
        self.ledger = ledger
        self.voters = settings.voter_set()
        self.need = quorum.majority(len(self.voters))
        self.reg = Registry()
        self.held: dict[str, Held] = {}
        self.moving: str | None = None  # the request whose manoeuvre is under way
        #: when this broker last sent an undock the docking service has not reported done:
        #: no new claim meanwhile (the docking service would refuse it as busy)
        self.undocking: dict[int, int] = {}  # dock -> when its undock was sent
        self.backoff_until: dict[str, int] = {}
        self.amussels: dict[str, m.AMusselStatus] = {}
        self.apads: dict[str, m.ApadStatus] = {}
        self.gps: m.GpsFix | None = None
        self.docks: dict[int, m.ChargeStatus] = {}
        #: when each aMussel's latest status and each dock's latest board status were heard
        self.amussel_heard_ns: dict[str, int] = {}
        self.dock_heard_ns: dict[int, int] = {}
        #: when this broker last let each aMussel go (an undock the docking service took)
        self.let_go_ns: dict[str, int] = {}
        self.energy_wh = settings.energy_budget_wh
        self.delivered_wh = 0.0
        self.last_pass_ns: int | None = None
        self.first_pass_ns: int | None = None
        #: the last ApadStatus put: when, and what in it changes a plan at once
        self.apad_sent_ns: int | None = None
        self.apad_sent_plan: tuple[Any, ...] | None = None
        self.apad_statuses = 0
        self.passes = 0
        #: data logs on their way to ``forward_to``: (aMussel, log) -> upload
        self.forwards: dict[tuple[str, str], datalog.Upload] = {}
        #: requests whose approach docked another aMussel instead: the next approach drives
        #: right up to the one asked for first, else the aMussel just let go, floating beside
        #: the aPad, is again the first cap its camera finds
        self.caught_instead: set[str] = set()
        #: aMussel -> (dock, since ns): caught instead of another, latched while its own
        #: request (held by another aPad) may come free to adopt
        self.holding: dict[str, tuple[int, int]] = {}
        self._forward_scan_ns = -(10**18)
        self.stats = Stats()
        self.rng = random.Random(hash(self.me) & 0xFFFF)
        self._restore()

    # --- persistence ------------------------------------------------------------------------
    def _restore(self) -> None:
        for event, request, created in self.ledger.requests():
            self.reg.on_event(event, created)
            entry = self.reg.get(event.request_id)
            if entry is not None:
                entry.request = request
                entry.created_ns = created
        for lease in self.ledger.held():
            entry = self.reg.get(lease.request_id)
            if entry is None or entry.ended:
                self.ledger.drop_held(lease.request_id)
                continue
            self.held[lease.request_id] = Held(
                lease, entry.event.amussel_id, entry.state, lease.dock_index, lease.sent_ns
            )
            if entry.state == m.RequestState.APPROACHING:
                self.held[lease.request_id].restored_ns = self.rt.now_ns()
                if self.moving is None:
                    # the docking service may still be on it: its next events are this one's
                    self.moving = lease.request_id
        if self.held:
            self.rt.log.info("restored held claims", extra={"fields": {"held": list(self.held)}})

    def _save(self, request_id: str) -> None:
        entry = self.reg.get(request_id)
        if entry is not None:
            self.ledger.save_request(entry.event, entry.request, entry.created_ns)

    # --- voting (on the bus's query thread) -------------------------------------------------
    def on_vote(self, payload: bytes) -> m.VoteReply:
        ask = decode(m.VoteAsk, payload)
        now = self.rt.now_ns()
        entry = self.reg.get(ask.request_id)
        current = self.ledger.vote(ask.request_id)
        d = quorum.decide(
            current,
            candidate=ask.candidate,
            epoch=ask.epoch,
            lease_s=ask.lease_s,
            release=ask.release,
            now_ns=now,
            ended=entry is not None and entry.ended,
        )
        if d.vote != current:
            self.ledger.set_vote(ask.request_id, d.vote)  # durable before the reply leaves
        return m.VoteReply(
            **self.rt.stamp(),
            voter=self.me,
            request_id=ask.request_id,
            granted=d.granted,
            holder=d.vote.holder if d.vote else None,
            epoch=d.vote.epoch if d.vote else 0,
            lease_left_s=max(0.0, (d.vote.until_ns - now) / NS) if d.vote else 0.0,
            reason=d.reason,
        )

    def on_table(self, _payload: bytes) -> m.RequestTable:
        entries = list(self.reg.entries.values())
        return m.RequestTable(
            **self.rt.stamp(),
            broker=self.me,
            requests=[e.event for e in entries],
            asks=[e.request for e in entries if e.request is not None],
        )

    def ask(
        self, request_id: str, amussel_id: str, epoch: int, dock: int | None, *, release: bool
    ) -> tuple[int, list[m.VoteReply]]:
        """One quorum round: the votes granted (by known voters) and every reply."""
        ask = m.VoteAsk(
            **self.rt.stamp(),
            request_id=request_id,
            amussel_id=amussel_id,
            candidate=self.me,
            dock_index=dock,
            epoch=epoch,
            lease_s=self.s.lease_s,
            release=release,
        )
        try:
            replies = list(
                self.rt.bus.request_all(
                    self.rt.keys.vote_all(), m.VoteReply, ask, timeout_s=self.s.vote_timeout_s
                )
            )
        except BusError as exc:
            self.rt.log.warning("vote round failed", extra={"fields": {"reason": str(exc)}})
            return 0, []
        seen: set[str] = set()
        granted = 0
        for r in replies:
            if r.voter in self.voters and r.voter not in seen and r.request_id == request_id:
                seen.add(r.voter)
                granted += int(r.granted)
        return granted, replies

    # --- publishing -------------------------------------------------------------------------
    def publish(
        self,
        request_id: str,
        state: m.RequestState,
        *,
        reason: str = "",
        epoch: int | None = None,
        dock: int | None = None,
        energy_wh: float = 0.0,
        apad: str | None = None,
    ) -> None:
        entry = self.reg.get(request_id)
        if entry is None:
            return
        held = self.held.get(request_id)
        event = m.RequestEvent(
            **self.rt.stamp(),
            request_id=request_id,
            amussel_id=entry.event.amussel_id,
            state=state,
            epoch=entry.event.epoch if epoch is None else epoch,
            apad_id=apad if apad is not None else (self.me if held else entry.event.apad_id),
            dock_index=dock if dock is not None else (held.dock_index if held else None),
            battery_soc=self._soc(entry.event.amussel_id),
            energy_wh=round(energy_wh, 4),
            reason=reason[:300],
        )
        self.reg.on_event(event, self.rt.now_ns())
        self._save(request_id)
        self.rt.bus.put(self.rt.keys.request_event(request_id), event)
        self.rt.log.info(
            "request",
            extra={"fields": {"request": request_id, "state": state.value, "reason": reason}},
        )

    def _need_wh(self, amussel_id: str) -> float:
        """Energy to fill one aMussel from what it last said (a 12 Wh pack at the charger's
        efficiency); unknown: assume empty."""
        soc = self._soc(amussel_id)
        if soc is None:
            entry = next(
                (
                    e
                    for e in self.reg.entries.values()
                    if e.event.amussel_id == amussel_id and e.request is not None
                ),
                None,
            )
            soc = entry.request.battery_soc if entry is not None and entry.request else 0.0
        return max(0.0, self.s.charge_until_soc - soc) * 12.0 / self.s.charger_efficiency

    def _soc(self, amussel_id: str) -> float | None:
        st = self.amussels.get(amussel_id)
        return st.battery_soc if st else None

    # --- the main pass ----------------------------------------------------------------------
    def step(self, inbox: dict[str, Any], alive: set[str]) -> None:
        now = self.rt.now_ns()
        dt_s = 0.0 if self.last_pass_ns is None else max(0.0, (now - self.last_pass_ns) / NS)
        self.last_pass_ns = now
        self.passes += 1
        if self.first_pass_ns is None:
            self.first_pass_ns = now
        for r in inbox["requests"].take():
            req = r.message
            entry = self.reg.get(req.request_id)
            if entry is not None and entry.event.amussel_id != req.amussel_id:
                continue  # a request id reused by another aMussel: the first one stands
            if self.reg.on_request(req, now) is not None or entry is not None:
                self._save(req.request_id)
        for r in inbox["events"].take():
            if self.reg.on_event(r.message, now):
                self._save(r.message.request_id)
        for r in inbox["amussels"].take():
            self.amussels[r.message.amussel_id] = r.message
            self.amussel_heard_ns[r.message.amussel_id] = now
        for r in inbox["apads"].take():
            self.apads[r.message.apad_id] = r.message
        fix = inbox["gps"].latest()
        if fix is not None:
            self.gps = fix.message
        for r in inbox["charge"].take():
            self.docks[r.message.dock_index] = r.message
            self.dock_heard_ns[r.message.dock_index] = now
        self._energy(dt_s)
        for r in inbox["dock_events"].take():
            self._on_docking_event(r.message)
        for r in inbox["datalog"].take():
            self._on_chunk(r.message)
        for r in inbox["acks"].take():
            self._on_forward_ack(r.message, now)
        self._forward(now, alive)
        self._expire(now)
        self._renew(now)
        if not self.s.voter_only:
            self._held_for_adoption(now)
            self._progress(now)
            self._schedule(now, alive)
            self._publish_apad(now)
        self.rt.detail.update(
            requests=self.reg.counts(),
            held=sorted(self.held),
            energy_wh=round(self.energy_wh, 2),
            passes=self.passes,
            apad_statuses=self.apad_statuses,
            claims_won=self.stats.claims_won,
            claims_refused=self.stats.claims_refused,
            leases_lapsed=self.stats.leases_lapsed,
            claim_round_ms=self.stats.claim_round_ms[-2000:],
            chunks_stored=self.stats.chunks_stored,
            chunks_duplicate=self.stats.chunks_duplicate,
            logs_forwarded=self.stats.logs_forwarded,
            forward_resends=self.stats.forward_resends
            + sum(u.resends for u in self.forwards.values()),
            forwarding={
                f"{a}/{log}": f"{len(u.acked)}/{len(u.chunks)}"
                for (a, log), u in self.forwards.items()
            },
            hold_intervals=[list(h) for h in self.stats.hold_intervals[-500:]],
        )

    def _energy(self, dt_s: float) -> None:
        """The sharing budget: solar recharge, minus what the coils deliver (V x I from the
        dock boards, over the charger's efficiency)."""
        out_w = sum(c.coil_voltage_v * c.coil_current_a for c in self.docks.values() if c.charging)
        used = out_w * dt_s / 3600.0  # coil V x I: drawn from the battery
        if self.moving is not None:  # its thrusters draw from the same battery
            used += self.s.propulsion_w * dt_s / 3600.0
        self.delivered_wh += used
        for h in self.held.values():
            c = self.docks.get(h.dock_index) if h.dock_index is not None else None
            if c is not None and c.charging:
                h.energy_wh += c.coil_voltage_v * c.coil_current_a * dt_s / 3600.0
        self.energy_wh = min(
            self.s.energy_budget_wh,
            max(0.0, self.energy_wh - used + self.s.energy_recharge_w * dt_s / 3600.0),
        )

    def _expire(self, now: int) -> None:
        for e in self.reg.open_entries():
            ttl = e.request.ttl_s if e.request is not None else 3 * 86400.0
            if now - e.created_ns > ttl * NS:
                self.publish(
                    e.event.request_id,
                    m.RequestState.EXPIRED,
                    reason=f"not served within its {ttl / 3600:.0f} h time to live",
                )

    def _renew(self, now: int) -> None:
        for rid, h in list(self.held.items()):
            if not h.lease.valid(now):
                if h.state not in (m.RequestState.DOCKED, m.RequestState.CHARGING):
                    self._lapse(rid, h, now)
                    continue
                # it is latched in our dock: nobody else can take it (its status says where it
                # is docked), so keep charging it, let it go when done, and ask again meanwhile
                if not h.lapsed:
                    h.lapsed = True
                    self.stats.leases_lapsed += 1
                    self._close_interval(rid, h)  # no longer the claim's holder
                    self.rt.log.warning(
                        "claim lapsed while docked", extra={"fields": {"request": rid}}
                    )
            if h.lapsed or h.lease.renew_due(now, self.s.lease_s):
                sent = self.rt.now_ns()
                got, _ = self.ask(rid, h.amussel_id, h.lease.epoch, h.dock_index, release=False)
                if got >= self.need:
                    h.lease = quorum.lease_from(
                        rid, h.lease.epoch, h.dock_index, sent_ns=sent, lease_s=self.s.lease_s
                    )
                    if h.lapsed:  # the claim is ours again
                        self.stats.hold_intervals.append((rid, time.monotonic_ns(), None))
                    h.lapsed = False
                    self.ledger.set_held(h.lease)

    def _lapse(self, rid: str, h: Held, now: int) -> None:
        """The lease ran out without a renewal reaching a majority: this aPad no longer holds
        the claim, and stops acting on it."""
        self.stats.leases_lapsed += 1
        self._end_hold(rid)
        self.rt.log.warning("claim lapsed", extra={"fields": {"request": rid}})
        if self.moving == rid:
            self._command(m.DockingAction.ABORT)
            self.moving = None
        if h.state in (m.RequestState.CLAIMED, m.RequestState.APPROACHING):
            self.publish(rid, m.RequestState.FAILED, reason="claim lease lapsed (lost the quorum)")
        self.backoff_until[rid] = now + int(self.s.backoff_s * NS)

    def _end_hold(self, rid: str) -> None:
        h = self.held.pop(rid, None)
        self.ledger.drop_held(rid)
        if h is not None:
            self._close_interval(rid, h)

    def _close_interval(self, rid: str, h: Held) -> None:
        end = (
            time.monotonic_ns()
        )  # a lapse is noticed at the next pass: the claim ended at its lease
        end -= max(0, self.rt.now_ns() - h.lease.until_ns)
        for i, (r, start, stop) in enumerate(self.stats.hold_intervals):
            if r == rid and stop is None:
                self.stats.hold_intervals[i] = (r, start, end)

    def _release(self, rid: str) -> None:
        h = self.held.get(rid)
        if h is not None:
            self._end_hold(rid)
            self.ask(rid, h.amussel_id, h.lease.epoch, h.dock_index, release=True)

    # --- the aPad's work ----------------------------------------------------------------------
    def _command(self, action: m.DockingAction, **kw: Any) -> m.DockingReply | None:
        cmd = m.DockingCommand(**self.rt.stamp(), action=action, **kw)
        try:
            reply = self.rt.bus.request(
                self.rt.keys.docking_command(), m.DockingReply, cmd, timeout_s=5.0
            )
        except BusError as exc:
            self.rt.log.warning("docking command failed", extra={"fields": {"reason": str(exc)}})
            return None
        if action == m.DockingAction.UNDOCK and reply.ok and kw.get("dock_index") is not None:
            self.undocking[int(kw["dock_index"])] = self.rt.now_ns()
        return reply

    def _free_docks(self) -> list[int]:
        used = {h.dock_index for h in self.held.values()}
        return [
            i
            for i in DOCK_INDICES
            if i not in used
            and not (
                i in self.docks
                and self.docks[i].amussel_id is not None
                and self.docks[i].latch != m.LatchState.OPEN
            )
        ]

    def _on_docking_event(self, ev: m.DockingEvent) -> None:
        k = m.DockingEventKind
        if ev.kind == k.ABORTED:
            self.undocking.clear()
        elif ev.kind == k.UNDOCKED:
            # an undock names its dock; one that does not (an older docking service) ends all
            if ev.dock_index is None:
                self.undocking.clear()
            else:
                self.undocking.pop(ev.dock_index, None)
        rid = self.moving
        h = self.held.get(rid) if rid else None
        if rid is None or h is None:
            return
        if (
            ev.kind == k.DOCKED
            and h.state == m.RequestState.APPROACHING
            and ev.amussel_id not in (None, h.amussel_id)
        ):
            # another aMussel floated into the dock first: not this request's. Keep it when it
            # asked for docking too (its request is adopted by a vote), else let it go again;
            # either way this request goes back to the swarm
            self.moving = None
            dock = ev.dock_index if ev.dock_index is not None else h.dock_index
            now = self.rt.now_ns()
            self.publish(rid, m.RequestState.FAILED, reason=f"docked {ev.amussel_id} instead of it")
            self.caught_instead.add(rid)
            self._release(rid)
            self.backoff_until[rid] = now + int(self.s.backoff_s * NS)
            if dock is None or self._adopt(ev.amussel_id, dock, now) is None:
                if dock is not None and self._requested_elsewhere(ev.amussel_id):
                    self.holding[ev.amussel_id] = (dock, now)
                else:
                    self._let_go(ev.amussel_id, dock, now)
        elif ev.kind == k.DOCKED and h.state == m.RequestState.APPROACHING:
            self.caught_instead.discard(rid)
            h.state, h.docked_ns = m.RequestState.DOCKED, self.rt.now_ns()
            h.dock_index = ev.dock_index if ev.dock_index is not None else h.dock_index
            self.moving = None
            self.publish(rid, m.RequestState.DOCKED, dock=h.dock_index)
        elif ev.kind in (k.ATTEMPT_FAILED, k.ABORTED) and h.state == m.RequestState.APPROACHING:
            self.moving = None
            self.publish(rid, m.RequestState.FAILED, reason=f"docking: {ev.message or ev.kind}")
            self._release(rid)
            self.backoff_until[rid] = self.rt.now_ns() + int(self.s.backoff_s * NS)
        elif ev.kind == k.ARRIVED and h.driving and h.state == m.RequestState.APPROACHING:
            h.driving = False
            self._dock_now(rid, h, self.rt.now_ns())
        elif ev.kind == k.ARRIVED and h.finishing:
            self._undock(rid, h, relocated=True)
        elif ev.kind == k.UNDOCKED and h.finishing:
            self.moving = None

    def _undock(self, rid: str, h: Held, *, relocated: bool) -> None:
        reply = self._command(m.DockingAction.UNDOCK, dock_index=h.dock_index)
        self.moving = None
        if reply is None or not reply.ok:
            why = reply.message if reply else "no reply"
            self.rt.log.warning("undock refused", extra={"fields": {"request": rid, "why": why}})
            return  # tried again at the next pass
        self.let_go_ns[h.amussel_id] = self.rt.now_ns()
        state = m.RequestState.RELOCATED if relocated else m.RequestState.RELEASED
        self.publish(rid, state, energy_wh=h.energy_wh, reason=f"{h.energy_wh:.2f} Wh delivered")
        self._release(rid)

    def _progress(self, now: int) -> None:
        for rid, h in list(self.held.items()):
            c = self.docks.get(h.dock_index) if h.dock_index is not None else None
            if h.state == m.RequestState.APPROACHING and not h.driving:
                st = self.amussels.get(h.amussel_id)
                orphan = h.restored_ns is not None and now - h.restored_ns > RESTORED_GRACE_S * NS
                if orphan and (
                    (c is not None and c.amussel_id == h.amussel_id)
                    or (st is not None and st.docked_to == self.me)
                ):
                    # docked while this broker was not listening (it restarted mid-approach):
                    # the dock board and the aMussel's own status say so
                    h.state, h.restored_ns, h.since_ns = m.RequestState.DOCKED, None, now
                    h.docked_ns = now
                    self.moving = None if self.moving == rid else self.moving
                    self.publish(rid, m.RequestState.DOCKED, reason="found docked here")
                elif now - h.since_ns > self.s.approach_timeout_s * NS:
                    self.rt.log.warning("approach timed out", extra={"fields": {"request": rid}})
                    self._command(m.DockingAction.ABORT)
                    self.moving = None if self.moving == rid else self.moving
                    self.publish(
                        rid,
                        m.RequestState.FAILED,
                        reason=f"no docking within {self.s.approach_timeout_s:.0f} s",
                    )
                    self._release(rid)
                    self.backoff_until[rid] = now + int(self.s.backoff_s * NS)
                    continue
            if h.state in (m.RequestState.DOCKED, m.RequestState.CHARGING) and self._left_dock(
                rid, h, now
            ):
                continue
            if h.state == m.RequestState.DOCKED and c is not None and c.charging:
                h.state = m.RequestState.CHARGING
                h.since_ns = now
                self.publish(rid, m.RequestState.CHARGING)
            if h.state in (m.RequestState.DOCKED, m.RequestState.CHARGING) and not h.finishing:
                soc = self._soc(h.amussel_id)
                full = soc is not None and soc >= self.s.charge_until_soc
                too_long = now - h.since_ns > self.s.max_charge_s * NS
                if (full or too_long) and self.moving is None:
                    h.finishing = True
                    self._finish(rid, h)
            elif h.finishing and self.moving is None and h.state != m.RequestState.APPROACHING:
                self._finish(rid, h)

    def _latched_here(
        self, amussel_id: str, dock: int | None, after_ns: int, now: int
    ) -> bool | None:
        """What the statuses heard after ``after_ns`` and in the last ``FRESH_S`` say of
        ``amussel_id`` in ``dock``: True (latched there), False (somewhere else), None (nothing
        heard: a board that went quiet is no evidence either way)."""

        def fresh(heard: int | None) -> bool:
            return heard is not None and heard > after_ns and now - heard <= FRESH_S * NS

        st = self.amussels.get(amussel_id)
        st_new = st is not None and fresh(self.amussel_heard_ns.get(amussel_id))
        c = self.docks.get(dock) if dock is not None else None
        c_new = c is not None and dock is not None and fresh(self.dock_heard_ns.get(dock))
        if (st_new and st is not None and st.docked_to == self.me) or (
            c_new
            and c is not None
            and c.latch != m.LatchState.OPEN
            and c.amussel_id in (None, amussel_id)
        ):
            return True
        return False if st_new or c_new else None

    def _left_dock(self, rid: str, h: Held, now: int) -> bool:
        """Fail a docked request whose aMussel has not been where it should be for
        ``LEFT_DOCK_S`` (else it would wait for a charge that never comes)."""
        after = h.docked_ns if h.docked_ns is not None else h.since_ns
        if self._latched_here(h.amussel_id, h.dock_index, after, now) is not False:
            h.gone_since_ns = None
            return False
        if h.gone_since_ns is None:
            h.gone_since_ns = now
        if now - h.gone_since_ns < LEFT_DOCK_S * NS:
            return False
        self.rt.log.warning(
            "aMussel left the dock", extra={"fields": {"request": rid, "dock": h.dock_index}}
        )
        self.publish(
            rid,
            m.RequestState.FAILED,
            reason=f"{h.amussel_id} not in dock {h.dock_index} for {LEFT_DOCK_S:.0f} s",
        )
        self._release(rid)
        self.backoff_until[rid] = now + int(self.s.backoff_s * NS)
        return True

    def _finish(self, rid: str, h: Held) -> None:
        entry = self.reg.get(rid)
        home = None
        waiting = any(e.event.request_id != rid for e in self.reg.open_entries())
        # carry it back to its station only when nobody else is waiting for an aPad
        if (
            entry is not None
            and entry.request is not None
            and self.s.policy == "energy"
            and not waiting
        ):
            r = entry.request
            if r.home_north_m is not None and r.home_east_m is not None and self.gps:
                far = math.hypot(self.gps.north_m - r.home_north_m, self.gps.east_m - r.home_east_m)
                if self.s.relocate_beyond_m is not None and far > self.s.relocate_beyond_m:
                    home = (r.home_north_m, r.home_east_m)
        if home is not None and h.relocate_to is None:
            h.relocate_to = home
            reply = self._command(
                m.DockingAction.GOTO, north_m=home[0], east_m=home[1], tolerance_m=5.0
            )
            if reply is not None and reply.ok:
                self.moving = rid
                return
        self._undock(rid, h, relocated=h.relocate_to is not None)

    def _claimable(self, e_state: m.RequestState, holder: str | None, alive: set[str]) -> bool:
        if e_state in (m.RequestState.OPEN, m.RequestState.FAILED):
            return True
        # worked on by an aPad that is gone: the voters let it go when its lease ends
        return e_state in ACTIVE_STATES and holder is not None and holder not in alive

    def _schedule(self, now: int, alive: set[str]) -> None:
        if self.moving is not None or self.s.policy == "none":
            return
        for dock, sent in list(self.undocking.items()):
            if now - sent < UNDOCK_WAIT_S * NS:
                return  # the aPad is still letting an aMussel go
            del self.undocking[dock]  # no word of it: the next command will tell
        free = self._free_docks()
        if not free or self.gps is None:
            return
        unheard = [a for a in alive if a != self.me and a not in self.apads]
        started = self.first_pass_ns if self.first_pass_ns is not None else now
        if unheard and now - started < self.s.listen_first_s * NS:
            return  # plan with the other aPads' positions and docks, not as if alone
        views: list[RequestView] = []
        for e in self.reg.entries.values():
            if not self._claimable(e.state, e.event.apad_id, alive) or e.request is None:
                continue
            st = self.amussels.get(e.event.amussel_id)
            if st is not None and st.docked_to == self.me:
                # latched here with its request open (a claim that lapsed on the way in, or a
                # restart): take it by a vote where it is, rather than leave it in the dock;
                # not on a status from before this broker let it go (it is drifting off)
                held_in = next(
                    (i for i, c in self.docks.items() if c.amussel_id == st.amussel_id), None
                )
                settled = self.let_go_ns.get(st.amussel_id, -(10**18)) + int(LET_GO_SETTLE_S * NS)
                if (
                    held_in is not None
                    and self._latched_here(st.amussel_id, held_in, settled, now)
                    and self._adopt(st.amussel_id, held_in, now) is not None
                ):
                    return
                continue
            if st is not None and st.docked_to is not None:
                continue  # already held in some dock: never dock it twice
            r = e.request
            north = st.north_m if st is not None and st.north_m is not None else r.north_m
            east = st.east_m if st is not None and st.east_m is not None else r.east_m
            if north is None or east is None:
                continue
            soc = st.battery_soc if st is not None else r.battery_soc
            hours = (
                st.hours_to_empty
                if st is not None and st.hours_to_empty is not None
                else (r.hours_to_empty if r.hours_to_empty is not None else 24.0)
            )
            views.append(
                RequestView(
                    e.event.request_id,
                    e.event.amussel_id,
                    north,
                    east,
                    soc,
                    hours,
                    e.created_ns,
                    need_wh=max(0.0, self.s.charge_until_soc - soc)
                    * 12.0
                    / self.s.charger_efficiency,
                )
            )
        if not views:
            return
        apads = [ApadView(self.me, self.gps.north_m, self.gps.east_m, len(free), self.energy_wh)]
        for a in self.apads.values():
            if (
                a.apad_id != self.me
                and a.apad_id in alive
                and a.north_m is not None
                and a.east_m is not None
            ):
                apads.append(
                    ApadView(
                        a.apad_id,
                        a.north_m,
                        a.east_m,
                        len(a.free_docks),
                        a.energy_wh,
                        busy_s=120.0 if a.busy_request else 0.0,
                    )
                )
        # only this aPad's first request is claimed: the plan may stop there
        plan = POLICIES[self.s.policy](apads, views, until=self.me)
        for rid in plan.get(self.me, []):
            if self.backoff_until.get(rid, 0) > now:
                continue
            if self._claim(rid, free[0], now):
                return
            return  # one claim round per pass

    def on_claim_command(self, cmd: m.ClaimCommand) -> m.ClaimReply:
        now = self.rt.now_ns()
        entry = self.reg.get(cmd.request_id)
        free = self._free_docks()
        why = ""
        if self.s.voter_only:
            why = "this broker drives no aPad (voter only)"
        elif entry is None:
            why = f"unknown request {cmd.request_id}"
        elif entry.ended:
            why = f"request has ended ({entry.state.value})"
        elif cmd.request_id in self.held:
            why = "already held by this aPad"
        elif self.moving is not None:
            why = f"busy with {self.moving}"
        elif self.undocking:
            why = "busy releasing an aMussel"
        elif cmd.dock_index is not None and cmd.dock_index not in free:
            why = f"dock {cmd.dock_index} is not free (free: {free})"
        elif not free:
            why = "no free dock"
        elif self.energy_wh - self.s.reserve_wh < self._need_wh(entry.event.amussel_id):
            why = (
                f"not enough energy to share: {self.energy_wh:.0f} Wh left, reserve "
                f"{self.s.reserve_wh:.0f} Wh, this aMussel needs "
                f"{self._need_wh(entry.event.amussel_id):.0f} Wh"
            )
        if why:
            return m.ClaimReply(
                **self.rt.stamp(), ok=False, request_id=cmd.request_id, needed=self.need, reason=why
            )
        assert entry is not None
        dock = cmd.dock_index if cmd.dock_index is not None else free[0]
        # won, and still held: a claim the docking service refused is given back at once
        won = self._claim(cmd.request_id, dock, now) and cmd.request_id in self.held
        h = self.held.get(cmd.request_id)
        return m.ClaimReply(
            **self.rt.stamp(),
            ok=won,
            request_id=cmd.request_id,
            epoch=h.lease.epoch if h else entry.event.epoch,
            votes=self._last_votes,
            needed=self.need,
            reason=self._last_why,
        )

    _last_votes = 0
    _last_why = ""

    def _win(self, rid: str, dock: int, now: int) -> bool:
        """Ask the voters for ``rid`` at ``dock``; on a majority hold it (CLAIMED)."""
        entry = self.reg.get(rid)
        if entry is None:
            return False
        st = self.amussels.get(entry.event.amussel_id)
        if st is not None and st.docked_to is not None and st.docked_to != self.me:
            self._last_votes, self._last_why = 0, f"aMussel already docked to {st.docked_to}"
            return False
        epoch = entry.event.epoch + 1
        t0 = time.monotonic_ns()
        sent = self.rt.now_ns()
        got, replies = self.ask(rid, entry.event.amussel_id, epoch, dock, release=False)
        self.stats.claim_round_ms.append((time.monotonic_ns() - t0) / 1e6)
        self._last_votes = got
        self._last_why = "; ".join(f"{r.voter}: {r.reason}" for r in replies)
        if got < self.need:
            self.stats.claims_refused += 1
            if got:
                self.ask(rid, entry.event.amussel_id, epoch, dock, release=True)
            why = "; ".join(f"{r.voter}: {r.reason}" for r in replies if not r.granted)
            self.rt.log.info(
                "claim refused",
                extra={"fields": {"request": rid, "votes": got, "needed": self.need, "why": why}},
            )
            jitter = 0.5 + self.rng.random()
            self.backoff_until[rid] = now + int(self.s.backoff_s * jitter * NS)
            return False
        lease = quorum.lease_from(rid, epoch, dock, sent_ns=sent, lease_s=self.s.lease_s)
        self.ledger.set_held(lease)
        self.held[rid] = Held(lease, entry.event.amussel_id, m.RequestState.CLAIMED, dock, now)
        self.stats.claims_won += 1
        # held from when this broker knows it won (the replies are in), until it lets go
        self.stats.hold_intervals.append((rid, time.monotonic_ns(), None))
        self.publish(rid, m.RequestState.CLAIMED, epoch=epoch, dock=dock, apad=self.me)
        return True

    def _let_go(self, amussel_id: str, dock: int | None, now: int) -> None:
        reply = self._command(m.DockingAction.UNDOCK, dock_index=dock)
        if reply is not None and reply.ok:
            self.let_go_ns[amussel_id] = now

    def _requested_elsewhere(self, amussel_id: str) -> bool:
        """Whether the aMussel's own open request is held by another aPad now."""
        return any(
            e.event.amussel_id == amussel_id
            and e.event.request_id not in self.held
            and not e.ended
            and e.state not in (m.RequestState.OPEN, m.RequestState.FAILED)
            for e in self.reg.entries.values()
        )

    def _held_for_adoption(self, now: int) -> None:
        """Adopt the request of an aMussel held here once it comes free; let it go when it
        does not within ``HOLD_FOR_ADOPTION_S`` or nobody asks for it any more."""
        for amussel_id, (dock, since) in list(self.holding.items()):
            if self._adopt(amussel_id, dock, now) is not None:
                del self.holding[amussel_id]
            elif now - since > HOLD_FOR_ADOPTION_S * NS or (
                not self._requested_elsewhere(amussel_id) and not self._adoptable(amussel_id)
            ):
                del self.holding[amussel_id]
                self._let_go(amussel_id, dock, now)

    def _adoptable(self, amussel_id: str) -> bool:
        return any(
            e.event.amussel_id == amussel_id
            and e.event.request_id not in self.held
            and e.state in (m.RequestState.OPEN, m.RequestState.FAILED)
            for e in self.reg.entries.values()
        )

    def _adopt(self, amussel_id: str, dock: int, now: int) -> str | None:
        """An aMussel with an open request of its own floated into ``dock`` instead of the one
        asked for: claim its request by the same vote (nobody else can be about to dock it: it
        is latched here) and serve it where it is. Returns the adopted request id."""
        rid = next(
            (
                e.event.request_id
                for e in self.reg.entries.values()
                if e.event.amussel_id == amussel_id
                and e.event.request_id not in self.held
                and e.state in (m.RequestState.OPEN, m.RequestState.FAILED)
            ),
            None,
        )
        if rid is None or not self._win(rid, dock, now):
            return None
        self.held[rid].state, self.held[rid].docked_ns = m.RequestState.DOCKED, now
        self.publish(rid, m.RequestState.DOCKED, dock=dock, reason="docked in passing")
        return rid

    def _claim(self, rid: str, dock: int, now: int) -> bool:
        if not self._win(rid, dock, now):
            return False
        h = self.held[rid]
        h.state = m.RequestState.APPROACHING
        self.moving = rid
        where = self._whereabouts(h.amussel_id, rid)
        far = (
            math.hypot(where[0] - self.gps.north_m, where[1] - self.gps.east_m)
            if where is not None and self.gps is not None
            else 0.0
        )
        close_in = rid in self.caught_instead and far > CLOSE_IN_M
        if (
            where is not None
            and self.gps is not None
            and (far > self.s.search_within_m or close_in)
        ):
            # beyond what the camera finds: drive to a point short of it, then dock; after
            # another aMussel was caught instead, right up to it
            short_m = CLOSE_IN_M if close_in else 0.5 * self.s.search_within_m
            k = 1.0 - min(short_m, far) / far
            goal = (
                self.gps.north_m + k * (where[0] - self.gps.north_m),
                self.gps.east_m + k * (where[1] - self.gps.east_m),
            )
            reply = self._command(
                m.DockingAction.GOTO,
                north_m=goal[0],
                east_m=goal[1],
                tolerance_m=1.0 if close_in else 1.5,
            )
            if reply is not None and reply.ok:
                h.driving = True
                self.publish(rid, m.RequestState.APPROACHING, reason=f"driving to it ({far:.0f} m)")
                return True
            self._refused(rid, reply, now)
            return True
        self._dock_now(rid, h, now)
        return True

    def _dock_now(self, rid: str, h: Held, now: int) -> None:
        h.since_ns = now  # the approach's clock (approach_timeout_s) starts here
        reply = self._command(
            m.DockingAction.DOCK, dock_index=h.dock_index, amussel_id=h.amussel_id
        )
        if reply is None or not reply.ok:
            self._refused(rid, reply, now)
            return
        self.publish(rid, m.RequestState.APPROACHING)

    def _refused(self, rid: str, reply: m.DockingReply | None, now: int) -> None:
        why = reply.message if reply is not None else "docking service did not answer"
        self.moving = None
        self.publish(rid, m.RequestState.FAILED, reason=f"dock refused: {why}")
        self._release(rid)
        self.backoff_until[rid] = now + int(self.s.backoff_s * NS)
        self._last_why = f"claimed, but the docking service refused: {why}"

    def _whereabouts(self, amussel_id: str, rid: str) -> tuple[float, float] | None:
        """The aMussel's last reported position, else where its request said it was."""
        st = self.amussels.get(amussel_id)
        if st is not None and st.north_m is not None and st.east_m is not None:
            return st.north_m, st.east_m
        entry = self.reg.get(rid)
        r = entry.request if entry is not None else None
        if r is not None and r.north_m is not None and r.east_m is not None:
            return r.north_m, r.east_m
        return None

    def _publish_apad(self, now_ns: int) -> None:
        """This aPad's status for the swarm: at once when its free docks, its job or its queue
        changed, else once a period (``rate_hz``) for its position and energy. A pass runs on
        every message that arrives (up to 20 a second with four dock boards at 10 Hz), and a
        status per pass was that many puts over the WiFi, each waking every other broker."""
        plan = (self._free_docks(), self.moving, sorted(self.held)[:64])
        if (
            self.apad_sent_ns is not None
            and plan == self.apad_sent_plan
            and now_ns - self.apad_sent_ns < NS / self.s.rate_hz
        ):
            return
        self.apad_sent_ns, self.apad_sent_plan = now_ns, plan
        self.apad_statuses += 1
        self.pub_apad.put(
            m.ApadStatus(
                **self.rt.stamp(),
                apad_id=self.me,
                north_m=self.gps.north_m if self.gps else None,
                east_m=self.gps.east_m if self.gps else None,
                free_docks=plan[0],
                energy_wh=round(self.energy_wh, 3),
                busy_request=self.moving,
                queue=plan[2],
            )
        )

    # --- data sink ----------------------------------------------------------------------------
    def _on_chunk(self, c: m.DataLogChunk) -> None:
        if c.to_apad != self.me:
            return
        docked_here = any(
            h.amussel_id == c.amussel_id
            and h.state in (m.RequestState.DOCKED, m.RequestState.CHARGING)
            for h in self.held.values()
        )
        # an aPad's broker forwarding what it stored (to the shore)
        forwarded = c.sender_id.endswith("/broker") and c.sender_id.split("/")[0] in self.voters
        ok, reason = True, ""
        if self.s.datalog_accept == "docked" and not docked_here and not forwarded:
            ok, reason = False, "not docked at this aPad"
        elif c.chunk_index >= c.chunk_count:
            ok, reason = False, f"chunk {c.chunk_index} of {c.chunk_count}"
        else:
            try:
                data = datalog.check(c.data_b64, c.crc32)
            except ValueError as exc:
                ok, reason = False, str(exc)
            else:
                if self.ledger.store_chunk(
                    c.amussel_id,
                    c.log_id,
                    c.chunk_index,
                    c.chunk_count,
                    data,
                    c.crc32,
                    self.rt.now_ns(),
                ):
                    self.stats.chunks_stored += 1
                else:
                    self.stats.chunks_duplicate += 1
        if not ok:
            self.stats.chunks_refused += 1
        self.rt.bus.put(
            self.rt.keys.datalog_ack(c.amussel_id),
            m.DataLogAck(
                **self.rt.stamp(),
                apad_id=self.me,
                amussel_id=c.amussel_id,
                log_id=c.log_id,
                chunk_index=c.chunk_index,
                ok=ok,
                reason=reason,
            ),
        )

    # --- forwarding stored logs to the shore -------------------------------------------------
    def _forward(self, now: int, alive: set[str]) -> None:
        to = self.s.forward_to
        if to is None or to == self.me or to not in alive:
            return  # nowhere to send, or not reachable now: the logs wait in SQLite
        if not self.forwards and now - self._forward_scan_ns > FORWARD_SCAN_S * NS:
            self._forward_scan_ns = now
            for amussel_id, log_id in self.ledger.logs_to_forward(to)[:FORWARD_AT_ONCE]:
                chunks = [
                    datalog.Chunk(i, n, data, zlib.crc32(data))
                    for i, n, data in self.ledger.chunks(amussel_id, log_id)
                ]
                self.forwards[(amussel_id, log_id)] = datalog.Upload(
                    log_id, chunks, retry_s=self.s.forward_retry_s
                )
        for (amussel_id, log_id), upl in self.forwards.items():
            for c in upl.due(now):
                self.rt.bus.put(
                    self.rt.keys.datalog_chunk(amussel_id),
                    m.DataLogChunk(
                        **self.rt.stamp(),
                        amussel_id=amussel_id,
                        log_id=log_id,
                        chunk_index=c.index,
                        chunk_count=c.count,
                        to_apad=to,
                        data_b64=c.data_b64,
                        crc32=c.crc32,
                    ),
                )

    def _on_forward_ack(self, a: m.DataLogAck, now: int) -> None:
        upl = self.forwards.get((a.amussel_id, a.log_id))
        if upl is None or a.apad_id != self.s.forward_to:
            return
        upl.on_ack(a.chunk_index, a.ok)
        if not a.ok:
            self.rt.log.warning(
                "forwarded chunk refused",
                extra={"fields": {"log": a.log_id, "chunk": a.chunk_index, "why": a.reason}},
            )
        if upl.done:
            self.ledger.mark_forwarded(a.amussel_id, a.log_id, a.apad_id, now)
            del self.forwards[(a.amussel_id, a.log_id)]
            self.stats.logs_forwarded += 1
            self.stats.forward_resends += upl.resends
            self._forward_scan_ns = -(10**18)  # look for the next at once
            self.rt.log.info(
                "data log forwarded",
                extra={"fields": {"amussel": a.amussel_id, "log": a.log_id, "to": a.apad_id}},
            )

    pub_apad: Any = None


def main(settings: BrokerSettings, rt: Runtime) -> None:
    ledger = Ledger(settings.ledger if settings.ledger is not None else ":memory:")
    broker = Broker(settings, rt, ledger)
    bus, keys = rt.bus, rt.keys
    inbox: dict[str, Any] = {
        "requests": bus.subscribe(
            m.DockingRequest, keys.docking_request_all(), latest_only=False, history=True
        ),
        "events": bus.subscribe(m.RequestEvent, keys.request_event_all(), latest_only=False),
        # statuses that only refresh what a pass reads (a position, a charge, a dock board's
        # state) wait for the next pass (``rate_hz``) instead of starting one: four dock
        # boards at 10 Hz started 20 passes a second, and a swarm's aMussels one each
        "amussels": bus.subscribe(
            m.AMusselStatus, keys.amussel_status_all(), latest_only=False, wakes=False
        ),
        "apads": bus.subscribe(
            m.ApadStatus, keys.apad_status_all(), latest_only=False, wakes=False
        ),
        "gps": bus.subscribe(m.GpsFix, keys.gps(), latest_only=True, wakes=False),
        "charge": bus.subscribe(
            m.ChargeStatus, keys.charge_status_all(), latest_only=False, wakes=False
        ),
        "dock_events": bus.subscribe(m.DockingEvent, keys.docking_event(), latest_only=False),
        "datalog": bus.subscribe(
            m.DataLogChunk, f"{keys.namespace}/amussel/*/datalog", latest_only=False
        ),
        "acks": bus.subscribe(
            m.DataLogAck, f"{keys.namespace}/amussel/*/datalog/ack", latest_only=False
        ),
    }
    broker.pub_apad = bus.publisher(keys.apad_status(), latest_only=True)
    bus.will_put(keys.request_event_all())
    bus.will_put(f"{keys.namespace}/amussel/*/datalog/ack")
    bus.will_put(f"{keys.namespace}/amussel/*/datalog")  # forwarding stored logs
    bus.will_ask(keys.vote_all())
    bus.will_ask(f"{keys.namespace}/apad/*/broker/requests")
    bus.will_ask(keys.docking_command())
    alive_watch = bus.watch_alive(f"{keys.namespace}/@alive/*/broker")
    bus.serve(keys.vote(), broker.on_vote)
    bus.serve(keys.requests(), broker.on_table)
    steps: DeferredQueries = bus.serve_deferred(keys.step_sync())
    claims: DeferredQueries = bus.serve_deferred(keys.claim_cmd())
    _catch_up(broker, rt)
    last_sync_ns = rt.now_ns()
    period_s = 1.0 / settings.rate_hz
    try:
        while not rt.stop.is_set():
            started = time.monotonic()
            pending = steps.take()
            if settings.lockstep and not pending:
                bus.wait(0.2)
                continue
            target = 0
            good = []
            for q, payload in pending:
                try:
                    target = max(target, decode(m.StepSync, payload).sim_time_ns)
                    good.append(q)
                except DecodeError as exc:  # answered (and dropped) here, never again below
                    DeferredQueries.reply_err(q, str(exc))
            if target:
                rt.clock.sleep_until_ns(target, rt.stop)
            alive = {keys.parse_alive(k)[0] for k in alive_watch.alive()}
            try:
                broker.step(inbox, alive | {broker.me})
            except ValidationError as exc:  # a message this pass built is refused: log, go on
                rt.log.warning("broker pass failed", extra={"fields": {"reason": str(exc)}})
            for q, payload in claims.take():
                try:
                    DeferredQueries.reply(
                        q, broker.on_claim_command(decode(m.ClaimCommand, payload))
                    )
                except (DecodeError, ValidationError) as exc:
                    DeferredQueries.reply_err(q, str(exc))
            if rt.now_ns() - last_sync_ns > settings.sync_s * NS:
                last_sync_ns = rt.now_ns()
                _catch_up(broker, rt)
            for q in good:
                DeferredQueries.reply(
                    q, m.StepDone(**rt.stamp(), broker=broker.me, sim_time_ns=rt.now_ns())
                )
            if not settings.lockstep:
                _rest(bus, rt, started, period_s)
    finally:
        ledger.close()


#: at most one pass this often: a pass runs when a message or query arrives, but never closer
#: to the last one than this (the broker publishes its own status each pass and hears it, so
#: without a floor it woke itself into a pass per message: 0.73 of a core on an idle vehicle)
MIN_PASS_S = 0.05


def _rest(bus: Bus, rt: Runtime, started: float, period_s: float) -> None:
    """Until the next pass: at least ``MIN_PASS_S`` after ``started``, then until a message or
    query arrives, at most ``period_s`` after ``started``."""
    floor = started + MIN_PASS_S - time.monotonic()
    if floor > 0 and rt.stop.wait(floor):
        return
    left = started + period_s - time.monotonic()
    if left > 0:
        bus.wait(left)


def _catch_up(broker: Broker, rt: Runtime) -> None:
    """A late joiner (or a restarted broker) learns the swarm's current state from the other
    brokers' tables; the merge is order-free, so this and the live events may interleave."""
    try:
        tables = list(
            rt.bus.request_all(
                f"{rt.keys.namespace}/apad/*/broker/requests", m.RequestTable, timeout_s=1.0
            )
        )
    except BusError:
        return
    now = rt.now_ns()
    changed: set[str] = set()
    for t in tables:
        if t.broker == broker.me:
            continue
        for ask in t.asks:
            if broker.reg.on_request(ask, now) is not None:
                changed.add(ask.request_id)
        for ev in t.requests:
            if broker.reg.on_event(ev, now):
                changed.add(ev.request_id)
    for rid in changed:
        broker._save(rid)


SPEC = ServiceSpec(
    "broker",
    BrokerSettings,
    main,
    description=(
        "Docking-request broker: quorum claims on aMussels' docking requests, the swarm's "
        "request table, this aPad's jobs through the docking service, and the data-log sink."
    ),
)


def entry(argv: list[str]) -> int:
    return SPEC.entry(argv)
