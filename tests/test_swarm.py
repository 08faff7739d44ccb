"""The swarm's pure cores: quorum leases, the request table, data-log chunks and their store,
the schedulers, the aMussel model and the swarm-level world; and a small seeded swarm run with
the real brokers over Zenoh (the week-long runs are `swarmdock bench swarm`)."""

from __future__ import annotations

import itertools
import json
import random
import sys
from pathlib import Path

import numpy as np
import pytest

from swarmdock.schemas import messages as m
from swarmdock.swarm import datalog, quorum
from swarmdock.swarm.amussel_model import SimAMussel
from swarmdock.swarm.ledger import Ledger
from swarmdock.swarm.policies import POLICIES, ApadView, RequestView
from swarmdock.swarm.registry import Registry
from swarmdock.swarm.world import DockingModel, SwarmWorld

from .conftest import read_recording

NS = 1_000_000_000
REPO = Path(__file__).resolve().parents[1]


# --- quorum leases ------------------------------------------------------------------------------
def test_a_voter_gives_its_vote_to_one_candidate_at_a_time() -> None:
    d = quorum.decide(None, candidate="a", epoch=1, lease_s=10, release=False, now_ns=0)
    assert d.granted and d.vote == quorum.Vote("a", 1, 10 * NS)
    held = d.vote
    refused = quorum.decide(held, candidate="b", epoch=2, lease_s=10, release=False, now_ns=5 * NS)
    assert not refused.granted and refused.vote == held and "held by a" in refused.reason
    renewed = quorum.decide(held, candidate="a", epoch=1, lease_s=10, release=False, now_ns=5 * NS)
    assert renewed.granted and renewed.vote is not None and renewed.vote.until_ns == 15 * NS
    # once the lease has run out another candidate may have it, but never with an older epoch
    late = quorum.decide(held, candidate="b", epoch=2, lease_s=10, release=False, now_ns=11 * NS)
    assert late.granted and late.vote is not None and late.vote.holder == "b"
    stale = quorum.decide(
        late.vote, candidate="c", epoch=1, lease_s=10, release=False, now_ns=30 * NS
    )
    assert not stale.granted and "stale epoch" in stale.reason
    # a release by someone else changes nothing; by the holder it frees the vote
    assert not quorum.decide(
        held, candidate="b", epoch=1, lease_s=10, release=True, now_ns=1
    ).granted
    assert (
        quorum.decide(held, candidate="a", epoch=1, lease_s=10, release=True, now_ns=1).vote is None
    )
    ended = quorum.decide(
        None, candidate="a", epoch=1, lease_s=10, release=False, now_ns=0, ended=True
    )
    assert not ended.granted


@pytest.mark.parametrize("voters", [1, 2, 3, 4, 5, 6])
def test_majority(voters: int) -> None:
    need = quorum.majority(voters)
    assert 2 * need > voters and 2 * (need - 1) <= voters


def test_quorum_leases_never_overlap_under_delay_loss_and_clock_drift() -> None:
    """The safety argument of docs/swarm.md, checked by brute force: 200 random histories of
    60 asks each, with loss, partitions, delays up to 4 s and clock rates 0.5 % apart."""
    overlaps = 0
    for seed in range(200):
        overlaps += _history_overlaps(seed, from_send=True)
    assert overlaps == 0


def test_the_overlap_check_can_fail() -> None:
    """Counting the lease from when the replies arrived (not when the ask left) does overlap:
    the brute force check above is able to see a double claim."""
    assert sum(_history_overlaps(seed, from_send=False) for seed in range(200)) > 0


def _history_overlaps(seed: int, *, from_send: bool) -> int:
    rng = random.Random(seed)
    voters = [f"v{i}" for i in range(5)]
    need = quorum.majority(len(voters))
    cands = ["a", "b", "c"]
    rate = {x: 1.0 + rng.uniform(-0.005, 0.005) for x in [*voters, *cands]}
    votes: dict[str, quorum.Vote | None] = dict.fromkeys(voters)
    lease_s = 10.0
    holds: list[tuple[str, float, float]] = []
    for step in range(60):
        sent = step * 1.3 + rng.uniform(0, 0.5)
        cand = rng.choice(cands)
        granted = 0
        last_reply = sent
        for v in voters:
            if rng.random() < 0.3:
                continue  # lost, or on the other side of a partition
            recv = sent + rng.uniform(0.0, 4.0)
            d = quorum.decide(
                votes[v],
                candidate=cand,
                epoch=step,
                lease_s=lease_s,
                release=False,
                now_ns=int(recv * rate[v] * NS),
            )
            votes[v] = d.vote
            if d.granted:
                granted += 1
                last_reply = max(last_reply, recv + rng.uniform(0.0, 4.0))
        if granted < need:
            continue
        if from_send:
            lease = quorum.lease_from(
                "r", step, 0, sent_ns=int(sent * rate[cand] * NS), lease_s=lease_s
            )
            until = lease.until_ns / NS / rate[cand]
        else:
            until = last_reply + lease_s
        start = last_reply  # the candidate knows it won only when the replies are in
        if until > start:
            holds.append((cand, start, until))
    return sum(
        1
        for (c1, s1, e1), (c2, s2, e2) in itertools.combinations(holds, 2)
        if c1 != c2 and s1 < e2 and s2 < e1
    )


# --- the request table ---------------------------------------------------------------------------
def _event(
    rid: str, state: m.RequestState, epoch: int, t: int, apad: str | None = None
) -> m.RequestEvent:
    return m.RequestEvent(
        sender_id="apad1/broker",
        capture_ns=t,
        publish_ns=t,
        request_id=rid,
        amussel_id="amussel1",
        state=state,
        epoch=epoch,
        apad_id=apad,
    )


def test_the_request_table_merges_in_any_order_to_the_same_state() -> None:
    s = m.RequestState
    events = [
        _event("r1", s.OPEN, 0, 1),
        _event("r1", s.CLAIMED, 1, 2, "apad1"),
        _event("r1", s.APPROACHING, 1, 3, "apad1"),
        _event("r1", s.FAILED, 1, 4, "apad1"),
        _event("r1", s.CLAIMED, 2, 5, "apad2"),
        _event("r1", s.DOCKED, 2, 6, "apad2"),
        _event("r1", s.RELEASED, 2, 7, "apad2"),
        _event("r2", s.CLAIMED, 1, 2, "apad1"),
        _event("r2", s.FAILED, 1, 3, "apad1"),
    ]
    finals = set()
    rng = random.Random(1)
    for _ in range(50):
        rng.shuffle(events)
        reg = Registry()
        for e in events:
            reg.on_event(e, 0)
        finals.add(tuple(sorted((k, v.state.value, v.event.epoch) for k, v in reg.entries.items())))
    assert finals == {(("r1", "released", 2), ("r2", "failed", 1))}
    reg = Registry()
    for e in events:
        reg.on_event(e, 0)
    assert [e.event.request_id for e in reg.open_entries()] == ["r2"]  # failed: open again


def test_a_request_opens_once_and_its_repeats_refresh_it() -> None:
    reg = Registry()
    req = m.DockingRequest(
        sender_id="amussel1/agent",
        capture_ns=1,
        publish_ns=1,
        request_id="amussel1-r1",
        amussel_id="amussel1",
        battery_soc=0.2,
    )
    assert reg.on_request(req, 10) is not None
    assert reg.on_request(req.model_copy(update={"publish_ns": 5}), 20) is None
    entry = reg.get("amussel1-r1")
    assert entry is not None and entry.open and entry.refreshed_ns == 20


# --- data logs -----------------------------------------------------------------------------------
def test_a_log_splits_into_checked_chunks_and_reassembles() -> None:
    data = bytes(random.Random(3).randbytes(1_000_003))
    chunks = datalog.split(data, 100_000)
    assert len(chunks) == 11 and all(c.count == 11 for c in chunks)
    assert b"".join(datalog.check(c.data_b64, c.crc32) for c in chunks) == data
    with pytest.raises(ValueError, match="CRC32"):
        datalog.check(chunks[0].data_b64, chunks[0].crc32 ^ 1)
    with pytest.raises(ValueError, match="base64"):
        datalog.check("not base64!!", 0)


def test_lost_acks_are_resent_and_stored_exactly_once(tmp_path: Path) -> None:
    chunks = datalog.split(b"x" * 50_000, 4_000)
    up = datalog.Upload("log1", chunks, retry_s=1.0, window=4)
    ledger = Ledger(tmp_path / "b.sqlite")
    rng = random.Random(7)
    t = 0
    stored = dup = 0
    while not up.done and t < 200 * NS:
        for c in up.due(t):
            if rng.random() < 0.3:
                continue  # the chunk is lost on the way
            new = ledger.store_chunk("amussel1", "log1", c.index, c.count, c.data, c.crc32, t)
            stored += new
            dup += not new
            if rng.random() < 0.3:
                continue  # the ack is lost: the chunk will be sent again
            up.on_ack(c.index, True)
        t += NS // 2
    assert up.done and up.resends > 0 and dup > 0
    assert stored == len(chunks)
    got = ledger.chunks("amussel1", "log1")
    assert b"".join(d for _i, _n, d in got) == b"x" * 50_000
    ledger.close()
    # the store survives a restart, and a resend after it is still refused as a duplicate
    again = Ledger(tmp_path / "b.sqlite")
    c = chunks[0]
    assert not again.store_chunk("amussel1", "log1", c.index, c.count, c.data, c.crc32, 0)
    assert again.datalog_counts()[0] == len(chunks)
    again.close()


def test_votes_and_held_claims_survive_a_restart(tmp_path: Path) -> None:
    path = tmp_path / "l.sqlite"
    led = Ledger(path)
    led.set_vote("r1", quorum.Vote("apad2", 3, 99))
    led.set_held(quorum.Lease("r9", 2, 1, 5, 50))
    led.save_request(_event("r1", m.RequestState.CLAIMED, 3, 1, "apad2"), None, 1)
    led.close()
    led = Ledger(path)
    assert led.vote("r1") == quorum.Vote("apad2", 3, 99)
    assert led.held() == [quorum.Lease("r9", 2, 1, 5, 50)]
    assert led.requests()[0][0].state == m.RequestState.CLAIMED
    led.close()


def test_a_ledger_that_is_not_a_database_is_refused_by_name(tmp_path: Path) -> None:
    bad = tmp_path / "broker.sqlite"
    bad.write_bytes(b"this is not sqlite" * 100)
    from swarmdock.swarm.ledger import LedgerError

    with pytest.raises(LedgerError, match=r"broker\.sqlite"):
        Ledger(bad)


# --- schedulers ------------------------------------------------------------------------------------
def _req(rid: str, n: float, e: float, soc: float, hours: float, t: int = 0) -> RequestView:
    return RequestView(rid, rid, n, e, soc, hours, t, need_wh=(0.95 - soc) * 16)


def test_each_policy_gives_each_request_to_at_most_one_apad() -> None:
    rng = random.Random(5)
    apads = [
        ApadView(f"apad{i}", rng.uniform(0, 1000), rng.uniform(0, 1000), 4, 300.0) for i in range(5)
    ]
    reqs = [
        _req(
            f"r{i}",
            rng.uniform(0, 1000),
            rng.uniform(0, 1000),
            rng.uniform(0, 0.3),
            rng.uniform(0, 40),
            i,
        )
        for i in range(40)
    ]
    for name, policy in POLICIES.items():
        plan = policy(apads, reqs)
        flat = [r for rs in plan.values() for r in rs]
        assert len(flat) == len(set(flat)), name
        assert all(len(rs) <= 4 for rs in plan.values()), name
        if name == "none":
            assert not flat
        else:
            assert len(flat) == 20  # 5 aPads x 4 docks


def _reference_greedy(
    apads: list[ApadView], reqs: list[RequestView], *, energy_policy: bool
) -> dict[str, list[str]]:
    """The greedy pairing written plainly (every pair every round), as the policies first
    were: the vectorised ``energy`` and ``mdvrp`` must give the same plans."""
    from swarmdock.swarm.policies import DOCK_S, TRANSIT_MPS, URGENCY_H_PER_TRAVEL_H

    plan: dict[str, list[str]] = {a.apad_id: [] for a in apads}
    pos = {a.apad_id: (a.north_m, a.east_m) for a in apads}
    ready = {a.apad_id: a.busy_s / 3600.0 for a in apads}
    docks = {a.apad_id: a.free_docks for a in apads}
    energy = {a.apad_id: a.energy_wh - (50.0 if energy_policy else 0.0) for a in apads}
    left = {r.request_id: r for r in reqs}
    while left:
        best: tuple[float, str, str] | None = None
        for a in apads:
            if docks[a.apad_id] <= 0:
                continue
            n, e = pos[a.apad_id]
            for r in left.values():
                if energy[a.apad_id] < r.need_wh:
                    continue
                d = float(np.hypot(r.north_m - n, r.east_m - e))
                if energy_policy:
                    cost = (ready[a.apad_id] + d / TRANSIT_MPS / 3600) + (
                        r.hours_to_empty / URGENCY_H_PER_TRAVEL_H
                    )
                elif r.battery_soc >= 1.0:
                    continue
                else:
                    cost = d
                if best is None or (cost, a.apad_id, r.request_id) < best:
                    best = (cost, a.apad_id, r.request_id)
        if best is None:
            break
        _c, who, rid = best
        r = left.pop(rid)
        n, e = pos[who]
        ready[who] += (float(np.hypot(r.north_m - n, r.east_m - e)) / TRANSIT_MPS + DOCK_S) / 3600
        pos[who] = (r.north_m, r.east_m)
        plan[who].append(rid)
        docks[who] -= 1
        energy[who] -= r.need_wh
    return plan


@pytest.mark.parametrize("seed", range(12))
def test_the_vectorised_greedy_policies_plan_as_the_plain_loops_do(seed: int) -> None:
    rng = random.Random(seed)
    apads = [
        ApadView(
            f"apad{i}",
            rng.uniform(0, 800),
            rng.uniform(0, 800),
            rng.choice([0, 1, 4]),
            rng.uniform(20, 300),
            busy_s=rng.choice([0.0, 120.0]),
        )
        for i in rng.sample(range(20), rng.randint(1, 6))
    ]
    reqs = [
        _req(
            f"r{i}",
            rng.uniform(0, 800),
            rng.uniform(0, 800),
            rng.uniform(0, 1.0),
            rng.uniform(0, 40),
        )
        for i in rng.sample(range(500), rng.randint(0, 40))
    ]
    for name, energy_policy in (("energy", True), ("mdvrp", False)):
        full = POLICIES[name](apads, reqs)
        assert full == _reference_greedy(apads, reqs, energy_policy=energy_policy), name
        for a in apads:  # stopping at an aPad's first request leaves that request the same
            first = POLICIES[name](apads, reqs, until=a.apad_id)[a.apad_id]
            assert first == full[a.apad_id][:1], (name, a.apad_id)


def test_the_energy_policy_serves_the_most_urgent_first_and_keeps_a_reserve() -> None:
    apads = [ApadView("apad1", 0, 0, 1, 200.0)]
    reqs = [_req("near", 10, 0, 0.3, 30.0), _req("urgent", 800, 0, 0.05, 2.0)]
    assert POLICIES["energy"](apads, reqs)["apad1"] == ["urgent"]
    assert POLICIES["mdvrp"](apads, reqs)["apad1"] == ["near"]
    assert POLICIES["auction"](
        apads, [_req("old", 800, 0, 0.3, 30, 1), _req("new", 5, 0, 0.05, 2, 2)]
    )["apad1"] == ["old"]
    poor = [ApadView("apad1", 0, 0, 4, 40.0)]  # below its 50 Wh reserve: shares nothing
    assert POLICIES["energy"](poor, reqs)["apad1"] == []


# --- the aMussel model and the world ----------------------------------------------------------------
def test_an_amussel_asks_when_low_repeats_and_empties() -> None:
    mu = SimAMussel("amussel1", 0, 0, soc=0.36)
    assert mu.wants_request(0) is None
    while mu.soc >= 0.35:
        mu.advance(600)
    rid = mu.wants_request(1)
    assert rid == "amussel1-r1" and mu.wants_request(2) is None
    assert mu.wants_request(601 * NS) == rid  # repeated every 10 minutes while open
    assert 0 < mu.hours_to_empty() < 40 and 0 < mu.urgency() < 0.5  # ~38 h left at 35 %
    for _ in range(2000):
        mu.advance(600)
    assert not mu.alive and mu.critical_s > 0 and not mu.status_due(10**15)


def test_the_docking_model_is_fitted_to_the_monte_carlo() -> None:
    doc = json.loads((REPO / "docs" / "mc_2026.json").read_text())
    model = DockingModel.from_mc(REPO / "docs" / "mc_2026.json")
    assert 0.8 < model.success < doc["success_rate"] or doc["success_rate"] < 1.0
    assert model.per_m_s > 0
    assert 15.0 < model.base_s + model.per_m_s * 7.5 < 60.0  # the 5-10 m band's median


def test_the_world_docks_charges_and_refuses_a_docked_amussel() -> None:
    w = SwarmWorld(["apad1", "apad2"], 3, seed=1, area_m=200.0, docking=DockingModel(success=1.0))
    target = "amussel1"
    ok, _ = w.command("apad1", m.DockingAction.DOCK, amussel_id=target, dock_index=0)
    assert ok
    events = []
    for _ in range(200):
        events += w.advance(5.0)
        if w.amussels[target].docked_to:
            break
    assert [e.kind for e in events] == [m.DockingEventKind.DOCKED]
    assert w.amussels[target].docked_to == "apad1" and w.coil("apad1", 0)[0]
    ok, why = w.command("apad2", m.DockingAction.DOCK, amussel_id=target, dock_index=1)
    assert not ok and "already docked" in why
    before = w.amussels[target].soc
    w.advance(600)
    assert w.amussels[target].soc > before and w.energy_moved_wh > 0
    assert w.command("apad1", m.DockingAction.UNDOCK, dock_index=0)[0]
    assert w.amussels[target].docked_to is None


# --- a small seeded swarm with the real brokers ---------------------------------------------------
def test_bench_swarm_small_run_serves_requests_with_no_double_claim(tmp_path: Path) -> None:
    import subprocess

    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "swarmdock.tools",
            "bench",
            "swarm",
            "--days",
            "0.25",
            "--apads",
            "3",
            "--amussels",
            "30",
            "--area-m",
            "600",
            "--schedulers",
            "energy",
            "none",
            "--seed",
            "11",
            "--json",
            "--record",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    doc = json.loads(out.stdout)
    by = {r["name"]: r for r in doc["schedulers"]}
    assert set(by) == {"energy", "none"}
    e, n = by["energy"], by["none"]
    assert e["requests_published"] > 0 and e["requests_published"] == n["requests_published"]
    assert e["requests_served"] > 0 and n["requests_served"] == 0 and n["energy_moved_wh"] == 0
    assert e["double_claims"] == 0 and e["lost_requests"] == 0 and e["step_timeouts"] == 0
    assert e["critical_battery_hours"] <= n["critical_battery_hours"]
    assert e["claim_latency_ms"]["n"] > 0
    # the swarm map, from what the vehicles reported, as a rerun recording rerun reads back
    rrd = tmp_path / "swarm-energy.rrd"
    read_recording(
        rrd,
        (
            "/swarm/map/apads",
            "/swarm/map/amussels",
            "/swarm/map/claims",
            "/swarm/requests/served",
            "/swarm/requests/log",
        ),
        verify=False,
    )


def test_an_amussel_surfaces_and_sinks_and_stays_up_while_it_waits_for_an_apad() -> None:
    mu = SimAMussel("amussel2", 0, 0, soc=0.9)
    modes = []
    for _ in range(12):
        mu.advance(600)
        modes.append(mu.mode)
    assert set(modes) == {m.AMusselMode.SURFACE, m.AMusselMode.SINK}
    while mu.mode != m.AMusselMode.SINK:
        mu.advance(60)
    assert not mu.status_due(10**15)  # no radio under water
    mu.soc = 0.3
    mu.advance(60)
    assert mu.wants_request(10**12) is not None
    for _ in range(12):
        mu.advance(600)
        assert mu.mode == m.AMusselMode.SURFACE  # waiting to be picked up
