"""The broker's guarantees with several real broker processes over real Zenoh routers: a race
for one request, a claim holder killed, brokers restarted, a partition healed, and a data-log
upload across a cut link and a restart (docs/swarm.md argues each case)."""

from __future__ import annotations

import contextlib
import hashlib
import itertools
import math
import signal
import sqlite3
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from swarmdock.schemas import messages as m
from swarmdock.schemas.keys import Keys
from swarmdock.tools import swarmnet as net

FAST = {"lease_s": 3.0, "rate_hz": 10.0, "backoff_s": 0.3, "sync_s": 1.0, "vote_timeout_s": 0.5}
VOTERS = ["apad1", "apad2", "shore"]


@pytest.fixture
def swarm(tmp_path: Path) -> Iterator[dict[str, Any]]:
    made: dict[str, Any] = {
        "procs": [],
        "buses": [],
        "links": [],
        "tmp": tmp_path,
        "ns": f"t{time.monotonic_ns() % 10**9}",
    }
    yield made
    for p in made["procs"]:
        net.kill(p, 15)
    for b in made["buses"]:
        b.close()
    for link in made["links"]:
        link.close()


def start_broker(sw: dict[str, Any], endpoint: str, vehicle: str, **sets: Any) -> Any:
    opts = {
        **FAST,
        "voters": VOTERS,
        "policy": "none",
        "ledger": str(sw["tmp"] / f"{vehicle}.sqlite"),
        **sets,
    }
    if vehicle == "shore":
        opts["voter_only"] = True
    p = net.spawn("broker", endpoint, vehicle, sw["ns"], sw["tmp"] / f"{vehicle}.log", **opts)
    sw["procs"].append(p)
    return p


def one_router(sw: dict[str, Any]) -> tuple[Any, str]:
    r, ep = net.router()
    sw["buses"].append(r)
    c = net.client(ep)
    sw["buses"].append(c)
    return c, ep


def up(sw: dict[str, Any], bus: Any, names: set[str]) -> None:
    """Wait until each broker is alive and has made its first pass: its liveliness token comes
    before its main has declared the claim and vote queryables."""
    net.wait_for(f"brokers {names}", lambda: names <= net.alive(bus, sw["ns"]), 40)
    for v in names:
        net.wait_for(
            f"{v}'s first pass",
            lambda v=v: (
                "requests"
                in (
                    _status_or_none(bus, sw["ns"], v) or m.ServiceStatus.model_construct(detail={})
                ).detail
            ),
            40,
        )


def two_sides(sw: dict[str, Any]) -> tuple[Any, tuple[str, Any], tuple[str, Any]]:
    """Two routers joined through a link that can be cut; (endpoint, client bus) per side."""
    r1, ep1 = net.router()
    link = net.CutLink(int(ep1.rsplit(":", 1)[1]))
    r2, ep2 = net.router(connect=[link.endpoint])
    side1, side2 = net.client(ep1), net.client(ep2)
    sw["buses"] += [r1, r2, side1, side2]
    sw["links"].append(link)
    return link, (ep1, side1), (ep2, side2)


def uploader(sw: dict[str, Any], endpoint: str, amussel: str, size: int, chunk: int) -> None:
    """An aMussel agent that uploads ``size`` bytes of log to apad1 at once, docked or not."""
    sw["procs"].append(
        net.spawn(
            "amussel",
            endpoint,
            "sim",
            sw["ns"],
            sw["tmp"] / "amussel.log",
            amussels=[amussel],
            soc_min=0.9,
            soc_max=0.9,
            upload_to="apad1",
            upload_bytes=size,
            chunk_bytes=chunk,
            retry_s=1.0,
            rate_hz=4.0,
        )
    )


def finished_upload(bus: Any, ns: str, amussel: str) -> dict[str, Any] | None:
    """The agent's record of ``amussel``'s upload once every chunk is acknowledged."""
    try:
        st = bus.request(Keys(ns, "sim").service_status("amussel"), m.ServiceStatus, timeout_s=2.0)
    except Exception:
        return None
    u = st.detail.get("uploads", {}).get(amussel)
    return u if u and u["done"] else None


def chunks_in(ledger: Path) -> int:
    """Data-log chunks in a broker's SQLite file (0 until the broker has made its tables)."""
    if not ledger.exists():
        return 0
    try:
        with sqlite3.connect(ledger) as db:
            return int(db.execute("SELECT COUNT(*) FROM datalog").fetchone()[0])
    except sqlite3.OperationalError:  # the file is there, its tables not yet
        return 0


def log_of(sw: dict[str, Any], vehicle: str) -> str:
    return (sw["tmp"] / f"{vehicle}.log").read_text(errors="replace")[-3000:]


def test_two_apads_race_for_one_request_and_one_wins(swarm: dict[str, Any]) -> None:
    bus, ep = one_router(swarm)
    ns = swarm["ns"]
    vehicles = net.Vehicles(bus, ns, "amussel1")
    for v in VOTERS:
        start_broker(swarm, ep, v)
    up(swarm, bus, set(VOTERS))
    net.request(bus, ns, "amussel1", "amussel1-r1")
    for v in VOTERS:
        net.wait_for(f"{v} knows the request", lambda v=v: "amussel1-r1" in net.table(bus, ns, v))
    replies: dict[str, m.ClaimReply] = {}
    go = threading.Barrier(2)

    def race(v: str) -> None:
        go.wait()
        replies[v] = net.claim(net.client(ep), ns, v, "amussel1-r1")

    threads = [threading.Thread(target=race, args=(v,)) for v in ("apad1", "apad2")]
    for t in threads:
        t.start()
    for t in threads:
        t.join(20)
    won = [v for v, r in replies.items() if r.ok]
    assert len(replies) == 2 and len(won) == 1, replies
    loser = ({"apad1", "apad2"} - set(won)).pop()
    assert "held by" in replies[loser].reason or replies[loser].votes < 2, replies[loser]
    # the loser asks again: still refused while the winner holds it (and renews)
    again = net.claim(bus, ns, loser, "amussel1-r1")
    assert not again.ok and f"held by {won[0]}" in again.reason
    # every broker's table converges on the winner's claim, and only the winner drives a dock
    for v in VOTERS:
        net.wait_for(
            f"{v} sees {won[0]}'s claim",
            lambda v=v: (
                (e := net.table(bus, ns, v).get("amussel1-r1")) is not None
                and e.apad_id == won[0]
                and e.state != m.RequestState.OPEN
            ),
        )
    assert {a for a, c in vehicles.commands if c.action == m.DockingAction.DOCK} == {won[0]}
    vehicles.close()


def test_a_claim_lapses_when_its_apad_dies_and_another_serves_it(swarm: dict[str, Any]) -> None:
    bus, ep = one_router(swarm)
    ns = swarm["ns"]
    vehicles = net.Vehicles(bus, ns, "amussel1", dock_s=5.0)  # apad1 dies while approaching
    p1 = start_broker(swarm, ep, "apad1")
    start_broker(swarm, ep, "shore")
    start_broker(swarm, ep, "apad2", policy="energy")  # schedules once it knows where it is
    up(swarm, bus, set(VOTERS))
    net.request(bus, ns, "amussel1", "amussel1-r1")
    net.wait_for("apad1 knows it", lambda: "amussel1-r1" in net.table(bus, ns, "apad1"))
    assert net.claim(bus, ns, "apad1", "amussel1-r1").ok
    vehicles.gps_for.add("apad2")
    time.sleep(1.0)
    assert not any(a == "apad2" for a, _ in vehicles.commands)  # refused while apad1 holds it
    t_kill = time.monotonic()
    net.kill(p1)  # SIGKILL, mid-approach
    vehicles._pending.clear()
    served = net.wait_for(
        "apad2 serves it to the end",
        lambda: (
            (e := net.table(bus, ns, "apad2").get("amussel1-r1")) is not None
            and e.state == m.RequestState.RELEASED
            and e
        ),
        40,
    )
    assert served.apad_id == "apad2" and served.epoch >= 2, served
    docks = [
        (a, time.monotonic()) for a, c in vehicles.commands if c.action == m.DockingAction.DOCK
    ]
    assert [a for a, _ in docks] == ["apad1", "apad2"]
    st = net.status(bus, ns, "apad2")
    print(
        f"re-offered and served {time.monotonic() - t_kill:.1f} s after the holder died "
        f"(lease {FAST['lease_s']} s); apad2 refused {st.detail['claims_refused']} times"
    )
    vehicles.close()


def test_brokers_restarted_forget_no_request_and_no_vote(swarm: dict[str, Any]) -> None:
    bus, ep = one_router(swarm)
    ns = swarm["ns"]
    long = {"lease_s": 60.0}
    vehicles = net.Vehicles(bus, ns, "amussel1", dock_s=600.0)
    procs = {v: start_broker(swarm, ep, v, **long) for v in VOTERS}
    up(swarm, bus, set(VOTERS))
    for i in (1, 2, 3):
        net.request(bus, ns, f"amussel{i}", f"amussel{i}-r1")
    net.wait_for("all three known", lambda: all(len(net.table(bus, ns, v)) == 3 for v in VOTERS))
    assert net.claim(bus, ns, "apad1", "amussel1-r1").ok
    net.wait_for(  # by every broker (each stores it at its next pass)
        "the claim is seen",
        lambda: all(
            net.state_of(bus, ns, v, "amussel1-r1") not in (None, m.RequestState.OPEN)
            for v in VOTERS
        ),
    )
    for p in procs.values():
        net.kill(p)  # every broker at once: nothing to catch up from
    net.wait_for("every token gone", lambda: not net.alive(bus, ns), 10)
    start_broker(swarm, ep, "shore", **long)
    up(swarm, bus, {"shore"})
    t = net.table(bus, ns, "shore")
    assert set(t) == {"amussel1-r1", "amussel2-r1", "amussel3-r1"}, log_of(swarm, "shore")
    assert t["amussel1-r1"].apad_id == "apad1"
    start_broker(swarm, ep, "apad2", **long)
    up(swarm, bus, {"shore", "apad2"})
    # shore's vote for apad1 survived its restart: apad2 gets only its own
    refused = net.claim(bus, ns, "apad2", "amussel1-r1")
    assert not refused.ok and "shore: held by apad1" in refused.reason, refused
    assert net.claim(bus, ns, "apad2", "amussel2-r1").ok  # the others are claimable as before
    start_broker(swarm, ep, "apad1", **long)
    up(swarm, bus, set(VOTERS))
    st = net.wait_for(
        "apad1 restored its claim",
        lambda: (
            (s := net.status(bus, ns, "apad1")) and "amussel1-r1" in s.detail.get("held", []) and s
        ),
    )
    assert st.detail["leases_lapsed"] == 0
    vehicles.close()


def test_a_broker_restarted_mid_approach_finds_its_amussel_docked_and_serves_it(
    swarm: dict[str, Any],
) -> None:
    """Killed after sending the dock command, back after the docking finished: the events of
    the docking are gone, the dock board and the aMussel's status say where it is."""
    bus, ep = one_router(swarm)
    ns = swarm["ns"]
    vehicles = net.Vehicles(bus, ns, "amussel1", dock_s=3.0, charge_s=2.0, apads=("apad1",))
    vehicles.gps_for.add("apad1")
    solo = {"voters": ["apad1"], "lease_s": 60.0}
    b = start_broker(swarm, ep, "apad1", **solo)
    up(swarm, bus, {"apad1"})
    net.request(bus, ns, "amussel1", "amussel1-r1")
    assert net.wait_for("apad1 knows it", lambda: "amussel1-r1" in net.table(bus, ns, "apad1"))
    assert net.claim(bus, ns, "apad1", "amussel1-r1").ok
    net.wait_for(
        "the dock command (after the drive)",
        lambda: any(c.action == m.DockingAction.DOCK for _a, c in vehicles.commands),
        20,
    )
    net.kill(b)
    net.wait_for("docked while the broker was down", lambda: vehicles.docked is not None, 10)
    start_broker(swarm, ep, "apad1", **solo)
    up(swarm, bus, {"apad1"})
    net.wait_for(
        "served to the end",
        lambda: net.state_of(bus, ns, "apad1", "amussel1-r1") == m.RequestState.RELEASED,
        30,
    )
    assert "found docked here" in log_of(swarm, "apad1")
    vehicles.close()


def test_a_partition_heals_without_a_double_claim(swarm: dict[str, Any]) -> None:
    ns = swarm["ns"]
    link, (ep1, side1), (ep2, side2) = two_sides(swarm)
    v1 = net.Vehicles(side1, ns, "amussel1", dock_s=600.0, apads=("apad1",))
    v2 = net.Vehicles(side2, ns, "amussel1", dock_s=600.0, apads=("apad2",))
    start_broker(swarm, ep1, "apad1")
    start_broker(swarm, ep2, "apad2")
    start_broker(swarm, ep2, "shore")
    up(swarm, side1, set(VOTERS))
    net.request(side2, ns, "amussel1", "amussel1-r1")
    net.wait_for("apad1 knows it", lambda: "amussel1-r1" in net.table(side1, ns, "apad1"))
    assert net.claim(side1, ns, "apad1", "amussel1-r1").ok
    link.cut()
    net.wait_for("the partition", lambda: net.alive(side2, ns) == {"apad2", "shore"}, 20)
    # the majority side gets the claim, but only once the minority holder's lease has ended
    won = net.wait_for(
        "apad2 claims on its side", lambda: net.claim(side2, ns, "apad2", "amussel1-r1").ok, 30
    )
    assert won
    # the minority side can claim nothing
    lone = net.claim(side1, ns, "apad1", "amussel1-r1")
    assert not lone.ok and lone.votes < 2
    link.heal()
    net.wait_for("healed", lambda: net.alive(side1, ns) == set(VOTERS), 30)
    net.wait_for(
        "apad1 learns apad2 holds it",
        lambda: (
            (e := net.table(side1, ns, "apad1").get("amussel1-r1")) is not None
            and e.apad_id == "apad2"
        ),
        20,
    )
    holds = []
    for v in ("apad1", "apad2"):
        for _rid, start, end in net.status(side1, ns, v).detail["hold_intervals"]:
            holds.append((v, start, end or time.monotonic_ns()))
    assert {h[0] for h in holds} == {"apad1", "apad2"}
    (a1, _s1, e1), (_a2, s2, _e2) = sorted(holds, key=lambda h: h[1])
    assert a1 == "apad1" and e1 < s2, f"overlapping claims: {holds}"
    docks = [a for a, c in v1.commands + v2.commands if c.action == m.DockingAction.DOCK]
    assert docks == ["apad1", "apad2"]
    v1.close()
    v2.close()


def test_a_data_log_upload_is_stored_exactly_once_across_a_cut_link_and_a_restart(
    swarm: dict[str, Any],
) -> None:
    ns = swarm["ns"]
    link, (ep1, side1), (ep2, side2) = two_sides(swarm)
    ledger = swarm["tmp"] / "apad1.sqlite"
    b = start_broker(swarm, ep1, "apad1", voters=["apad1"], datalog_accept="any")
    up(swarm, side1, {"apad1"})
    size, chunk = 3_000_000, 32_768  # 92 chunks
    uploader(swarm, ep2, "amussel7", size, chunk)

    def stored() -> int:
        return chunks_in(ledger)

    net.wait_for("the upload starts", lambda: stored() > 0, 40)
    link.cut()
    time.sleep(2.0)
    link.heal()
    net.wait_for("more arrives after the heal", lambda: stored() > 20, 40)
    net.kill(b)  # the aPad side restarts mid-upload
    b = start_broker(swarm, ep1, "apad1", voters=["apad1"], datalog_accept="any")
    done = net.wait_for("the upload completes", lambda: finished_upload(side2, ns, "amussel7"), 90)
    assert done["chunks"] == 92 and done["resends"] > 0, done
    with sqlite3.connect(ledger) as db:
        rows = db.execute(
            "SELECT chunk_index, data FROM datalog WHERE amussel_id = 'amussel7'"
            " ORDER BY chunk_index"
        ).fetchall()
    assert [i for i, _ in rows] == list(range(92))  # each chunk once, none missing
    assert hashlib.sha256(b"".join(d for _, d in rows)).hexdigest() == done["sha256"]


def test_stored_logs_reach_the_shore_exactly_once_across_a_cut_link_and_a_restart(
    swarm: dict[str, Any],
) -> None:
    """The aPad forwards what it stored to the shore's broker whenever that is alive; a cut
    WiFi link and a restarted shore broker leave each chunk stored there once."""
    ns = swarm["ns"]
    link, (ep1, side1), (ep2, _side2) = two_sides(swarm)
    shore_db = swarm["tmp"] / "shore.sqlite"
    voters = ["apad1", "shore"]
    # 1 pass a second, 8 chunks in flight: the 46 chunks take 6 s, so the cut lands mid-way
    start_broker(
        swarm,
        ep1,
        "apad1",
        voters=voters,
        datalog_accept="any",
        forward_retry_s=1.0,
        rate_hz=1.0,
    )
    up(swarm, side1, {"apad1"})
    size, chunk = 1_500_000, 32_768  # 46 chunks
    uploader(swarm, ep1, "amussel8", size, chunk)
    done = net.wait_for(
        "the aMussel's upload to the aPad completes",
        lambda: finished_upload(side1, ns, "amussel8"),
        60,
    )
    # the log waits on the aPad until the shore's broker is reachable
    shore = start_broker(swarm, ep2, "shore", voters=voters)

    def at_shore() -> int:
        return chunks_in(shore_db)

    net.wait_for("forwarding starts", lambda: at_shore() > 0, 60)
    link.cut()
    time.sleep(2.0)
    link.heal()
    net.wait_for("more arrives after the heal", lambda: at_shore() > 10, 40)
    # the shore hangs, then dies: what the aPad sent it meanwhile is never acknowledged, so
    # the restarted shore must be sent it again (a plain kill could land between two passes,
    # with nothing in flight, and lose nothing)
    shore.send_signal(signal.SIGSTOP)
    assert at_shore() < done["chunks"], "the forward ended before the shore hung: nothing to lose"
    time.sleep(2.5)  # > forward_retry_s, and shorter than Zenoh's 10 s lease: still "alive"
    net.kill(shore)
    start_broker(swarm, ep2, "shore", voters=voters)

    def forwarded() -> bool:
        try:
            st = side1.request(Keys(ns, "apad1").service_status("broker"), m.ServiceStatus)
        except Exception:
            return False
        return int(st.detail.get("logs_forwarded", 0)) >= 1

    net.wait_for("the aPad saw the whole log acknowledged", forwarded, 90)
    st = side1.request(Keys(ns, "apad1").service_status("broker"), m.ServiceStatus)
    assert st.detail["forward_resends"] > 0  # the cut and the restart lost chunks on the way
    with sqlite3.connect(shore_db) as db:
        rows = db.execute(
            "SELECT chunk_index, data FROM datalog WHERE amussel_id = 'amussel8'"
            " ORDER BY chunk_index"
        ).fetchall()
    assert [i for i, _ in rows] == list(range(done["chunks"]))  # each chunk once, none missing
    assert hashlib.sha256(b"".join(d for _, d in rows)).hexdigest() == done["sha256"]


def test_two_vehicles_with_their_own_routers_joined_share_one_claim_quorum(
    tmp_path: Path,
) -> None:
    """`swarmdock up --join`: each vehicle its own router, routers joined router to router."""
    from swarmdock.tools import wiring as w
    from swarmdock.tools.launcher import Stack

    real = w.load(w.REAL_WIRING)
    ns = f"j{time.monotonic_ns() % 10**9}"
    voters = ["apad1", "apad2"]
    first = Stack(
        real,
        services=["broker"],
        namespace=ns,
        vehicle_id="apad1",
        voters=voters,
        state_dir=tmp_path,
        log_dir=tmp_path / "a1",
    )
    with first:
        second = Stack(
            real,
            services=["broker"],
            namespace=ns,
            vehicle_id="apad2",
            voters=voters,
            join=[first.endpoint],
            state_dir=tmp_path,
            log_dir=tmp_path / "a2",
        )
        with second:
            assert first.wait_alive(40) == [] and second.wait_alive(40) == []
            assert first.bus is not None and second.bus is not None
            net.wait_for(
                "each router sees both brokers",
                lambda: (
                    net.alive(first.bus, ns) == set(voters)
                    and net.alive(second.bus, ns) == set(voters)
                ),
            )
            vehicles = net.Vehicles(first.bus, ns, "amussel1", dock_s=600.0)
            net.request(first.bus, ns, "amussel1", "amussel1-r1")
            net.wait_for(
                "apad2 hears the request over the joined routers",
                lambda: "amussel1-r1" in net.table(second.bus, ns, "apad2"),
            )
            won = net.claim(second.bus, ns, "apad2", "amussel1-r1")
            assert won.ok and won.votes == 2, won  # apad1's vote came across the router link
            refused = net.claim(first.bus, ns, "apad1", "amussel1-r1")
            assert not refused.ok and "held by apad2" in refused.reason
            vehicles.close()
    assert (tmp_path / "broker-apad1.sqlite").is_file()


def test_an_apad_without_energy_to_share_refuses_a_claim(swarm: dict[str, Any]) -> None:
    bus, ep = one_router(swarm)
    ns = swarm["ns"]
    start_broker(swarm, ep, "apad1", voters=["apad1"], energy_budget_wh=40.0, reserve_wh=30.0)
    up(swarm, bus, {"apad1"})
    net.request(bus, ns, "amussel1", "amussel1-r1", soc=0.1)
    net.wait_for("it knows the request", lambda: "amussel1-r1" in net.table(bus, ns, "apad1"))
    refused = net.claim(bus, ns, "apad1", "amussel1-r1")
    assert not refused.ok and "not enough energy" in refused.reason, refused
    assert net.table(bus, ns, "apad1")["amussel1-r1"].state == m.RequestState.OPEN


def test_an_apad_tells_the_swarm_its_status_once_a_period_not_once_a_pass(
    swarm: dict[str, Any],
) -> None:
    """Dock boards (four at 10 Hz) only refresh what the broker's next pass reads: they start
    no pass of their own. A docking request does start one, but while nothing in its plan
    changes, the aPad's status goes out over the WiFi once a period (``rate_hz``), not once a
    pass (each one wakes every other broker of the swarm)."""
    bus, ep = one_router(swarm)
    ns = swarm["ns"]
    start_broker(swarm, ep, "apad1", voters=["apad1"], rate_hz=2.0)
    up(swarm, bus, {"apad1"})
    keys = Keys(ns, "apad1")
    heard: list[float] = []
    sub = bus.session.declare_subscriber(
        keys.apad_status(), lambda _s: heard.append(time.monotonic())
    )
    boards = [bus.publisher(keys.charge_status(d), latest_only=True) for d in range(4)]

    def for_3_s(put: Any) -> tuple[int, int, int]:
        """Passes, statuses sent and statuses heard while ``put`` runs every 0.1 s for 3 s."""
        before = net.status(bus, ns, "apad1").detail
        t0 = time.monotonic()
        while time.monotonic() - t0 < 3.0:
            put(time.time_ns())
            time.sleep(0.1)
        after = net.status(bus, ns, "apad1").detail
        return (
            after["passes"] - before["passes"],
            after["apad_statuses"] - before["apad_statuses"],
            sum(t >= t0 for t in heard),
        )

    def board_states(now: int) -> None:
        for d, board in enumerate(boards):
            board.put(
                m.ChargeStatus(
                    sender_id="apad1/charger",
                    capture_ns=now,
                    publish_ns=now,
                    dock_index=d,
                    latch=m.LatchState.OPEN,
                    charging=False,
                )
            )

    passes, sent, statuses = for_3_s(board_states)
    assert passes <= 12, passes  # ~2 a second: the boards started none
    assert 3 <= statuses <= 9 and sent <= 9, (statuses, sent)
    # the same request again and again (an aMussel repeating its ask): a pass each time
    passes, sent, statuses = for_3_s(lambda _now: net.request(bus, ns, "amussel1", "amussel1-r1"))
    sub.undeclare()  # type: ignore[no-untyped-call]
    assert passes >= 15, passes
    assert 3 <= statuses <= 9 and sent <= 9, (statuses, sent, passes)  # ~2 a second


def test_a_flapping_link_never_gives_one_request_to_two_apads(swarm: dict[str, Any]) -> None:
    """WiFi that comes and goes (cut for 0.2-2.5 s, up for 0.3-2 s, for 15 s) while both sides
    keep trying to claim six requests: claims lapse and move, but never overlap, and every
    request is known on both sides at the end."""
    import random

    ns = swarm["ns"]
    link, (ep1, side1), (ep2, side2) = two_sides(swarm)
    # the stand-ins dock one aMussel each and refuse the rest: claims come and go all the time
    v1 = net.Vehicles(side1, ns, "amussel1", dock_s=0.2, charge_s=600.0, apads=("apad1",))
    v2 = net.Vehicles(side2, ns, "amussel1", dock_s=0.2, charge_s=600.0, apads=("apad2",))
    start_broker(swarm, ep1, "apad1")
    start_broker(swarm, ep2, "apad2")
    start_broker(swarm, ep2, "shore")
    up(swarm, side1, set(VOTERS))
    rids = [f"amussel{i}-r1" for i in range(1, 7)]
    for i, rid in enumerate(rids, 1):
        net.request(side2, ns, f"amussel{i}", rid)
    net.wait_for(
        "both sides know all six",
        lambda: all(
            set(rids) <= set(net.table(b, ns, v)) for b, v in ((side1, "apad1"), (side2, "apad2"))
        ),
    )
    stop = threading.Event()
    rng = random.Random(4)

    def flap() -> None:
        while not stop.is_set():
            link.cut()
            stop.wait(rng.uniform(0.2, 2.5))
            link.heal()
            stop.wait(rng.uniform(0.3, 2.0))

    def keep_claiming(bus: Any, vehicle: str, seed: int) -> None:
        r = random.Random(seed)
        while not stop.is_set():
            rid = r.choice(rids)
            # a reply lost on the flapping link: ask again
            with contextlib.suppress(Exception):
                net.claim(bus, ns, vehicle, rid)
            stop.wait(r.uniform(0.05, 0.3))

    threads = [
        threading.Thread(target=flap),
        threading.Thread(target=keep_claiming, args=(side1, "apad1", 1)),
        threading.Thread(target=keep_claiming, args=(side2, "apad2", 2)),
    ]
    for t in threads:
        t.start()
    time.sleep(15.0)
    stop.set()
    for t in threads:
        t.join(15)
    link.heal()
    net.wait_for("healed", lambda: net.alive(side1, ns) == set(VOTERS), 30)
    spans: dict[str, list[tuple[int, int, str]]] = {}
    for v in ("apad1", "apad2"):
        st = net.wait_for(f"{v}'s status", lambda v=v: _status_or_none(side1, ns, v), 10)
        for rid, start, end in st.detail["hold_intervals"]:
            spans.setdefault(rid, []).append((start, end or time.monotonic_ns(), v))
    assert spans, "nobody ever held a claim"
    for rid, s in spans.items():
        for (s1, e1, a1), (s2, e2, a2) in itertools.combinations(s, 2):
            assert a1 == a2 or not (s1 < e2 and s2 < e1), f"{rid} held by {a1} and {a2} at once"
    for b, v in ((side1, "apad1"), (side2, "apad2"), (side2, "shore")):
        assert set(rids) <= set(net.table(b, ns, v)), v  # nothing lost
    holders = {rid: [a for _, _, a in sorted(s)] for rid, s in spans.items()}
    assert sum(len(h) for h in holders.values()) > len(rids), holders  # claims really moved
    print(holders)
    v1.close()
    v2.close()


def _status_or_none(bus: Any, ns: str, vehicle: str) -> m.ServiceStatus | None:
    try:
        return net.status(bus, ns, vehicle)
    except Exception:
        return None


def test_a_holder_cut_off_with_the_amussel_latched_still_charges_and_releases_it(
    swarm: dict[str, Any],
) -> None:
    ns = swarm["ns"]
    link, (ep1, side1), (ep2, side2) = two_sides(swarm)
    v1 = net.Vehicles(side1, ns, "amussel1", dock_s=0.2, charge_s=8.0, apads=("apad1",))
    start_broker(swarm, ep1, "apad1")
    start_broker(swarm, ep2, "apad2")
    start_broker(swarm, ep2, "shore")
    up(swarm, side1, set(VOTERS))
    net.request(side2, ns, "amussel1", "amussel1-r1")
    net.wait_for("apad1 knows it", lambda: "amussel1-r1" in net.table(side1, ns, "apad1"))
    assert net.claim(side1, ns, "apad1", "amussel1-r1").ok
    net.wait_for(
        "docked and charging",
        lambda: net.state_of(side1, ns, "apad1", "amussel1-r1") == m.RequestState.CHARGING,
    )
    link.cut()  # longer than the 3 s lease: apad1 loses its quorum with the aMussel latched
    time.sleep(5.0)
    link.heal()
    done = net.wait_for(
        "released by apad1",
        lambda: (
            (e := net.table(side2, ns, "apad2").get("amussel1-r1")) is not None
            and e.state == m.RequestState.RELEASED
            and e
        ),
        40,
    )
    assert done.apad_id == "apad1"
    assert net.status(side1, ns, "apad1").detail["leases_lapsed"] >= 1
    assert [a for a, c in v1.commands if c.action == m.DockingAction.UNDOCK] == ["apad1"]
    v1.close()


def test_another_amussel_in_the_dock_fails_the_request_and_is_let_go(
    swarm: dict[str, Any],
) -> None:
    bus, ep = one_router(swarm)
    ns = swarm["ns"]
    vehicles = net.Vehicles(bus, ns, "amussel1", dock_s=0.2, apads=("apad1",))  # docks amussel1
    start_broker(swarm, ep, "apad1", voters=["apad1"])
    up(swarm, bus, {"apad1"})
    net.request(bus, ns, "amussel5", "amussel5-r1")
    net.wait_for("it knows the request", lambda: "amussel5-r1" in net.table(bus, ns, "apad1"))
    assert net.claim(bus, ns, "apad1", "amussel5-r1").ok
    failed = net.wait_for(
        "the request fails and is open again",
        lambda: (
            (e := net.table(bus, ns, "apad1").get("amussel5-r1")) is not None
            and e.state == m.RequestState.FAILED
            and e
        ),
        20,
    )
    assert "docked amussel1 instead" in failed.reason
    net.wait_for(
        "the stranger is let go",
        lambda: any(c.action == m.DockingAction.UNDOCK for _, c in vehicles.commands),
        10,
    )
    assert vehicles.docked is None
    vehicles.close()


def test_after_another_amussel_was_caught_instead_the_next_approach_drives_up_to_it(
    swarm: dict[str, Any],
) -> None:
    """Within the camera's search range the broker docks at once; when that caught another
    aMussel (let go beside the aPad, it is the first cap the camera finds again), the request's
    next approach first drives to 2 m short of the aMussel asked for."""
    bus, ep = one_router(swarm)
    ns = swarm["ns"]
    vehicles = net.Vehicles(bus, ns, "amussel1", dock_s=0.2, apads=("apad1",))  # docks amussel1
    vehicles.gps_for.add("apad1")  # at (0, 0); the request says (10, 10): 14 m
    start_broker(swarm, ep, "apad1", voters=["apad1"], search_within_m=20.0)
    up(swarm, bus, {"apad1"})
    net.request(bus, ns, "amussel5", "amussel5-r1")
    net.wait_for("it knows the request", lambda: "amussel5-r1" in net.table(bus, ns, "apad1"))
    assert net.claim(bus, ns, "apad1", "amussel5-r1").ok
    net.wait_for(
        "the stranger is let go",
        lambda: any(c.action == m.DockingAction.UNDOCK for _, c in vehicles.commands),
        20,
    )
    first = [c.action for _, c in vehicles.commands]
    assert first[0] == m.DockingAction.DOCK  # within search range: no drive first
    net.wait_for(
        "open again",
        lambda: net.state_of(bus, ns, "apad1", "amussel5-r1") == m.RequestState.FAILED,
        10,
    )

    def claimed() -> bool:
        # the request can reopen while the broker still lets the stranger go: it refuses a
        # claim then (a refusal changes nothing), and takes it once the undock is done
        reply = net.claim(bus, ns, "apad1", "amussel5-r1")
        assert reply.ok or reply.reason == "busy releasing an aMussel", reply
        return reply.ok

    net.wait_for("claimed again once the stranger is let go", claimed, 10)
    goto = net.wait_for(
        "a drive up to amussel5",
        lambda: next((c for _, c in vehicles.commands if c.action == m.DockingAction.GOTO), None),
        20,
    )
    short = 1.0 - 2.0 / math.hypot(10.0, 10.0)
    assert goto.north_m == pytest.approx(10.0 * short, abs=0.05)
    assert goto.east_m == pytest.approx(10.0 * short, abs=0.05)
    assert goto.tolerance_m == pytest.approx(1.0)
    vehicles.close()


def _served(bus: Any, ns: str, rid: str) -> bool:
    return net.state_of(bus, ns, "apad1", rid) == m.RequestState.RELEASED


def test_statuses_sent_before_an_undock_do_not_dock_the_next_request_in_passing(
    swarm: dict[str, Any],
) -> None:
    """The aMussel's and the dock board's statuses from just before its undock arrive after
    it: the broker must not take them for the aMussel latched again and adopt its next request
    (it then waited for a charge that never came: the lossy WiFi test caught it)."""
    bus, ep = one_router(swarm)
    ns = swarm["ns"]
    vehicles = net.Vehicles(
        bus, ns, "amussel1", dock_s=0.2, charge_s=1.0, apads=("apad1",), late_s=1.5
    )
    vehicles.gps_for.add("apad1")
    start_broker(swarm, ep, "apad1", voters=["apad1"], policy="energy")
    up(swarm, bus, {"apad1"})
    net.request(bus, ns, "amussel1", "amussel1-r1")
    net.wait_for("r1 served", lambda: _served(bus, ns, "amussel1-r1"), 30)
    net.request(bus, ns, "amussel1", "amussel1-r2")  # while the late statuses still arrive
    net.wait_for("r2 served", lambda: _served(bus, ns, "amussel1-r2"), 40)
    assert "docked in passing" not in log_of(swarm, "apad1")
    docks = [c for _a, c in vehicles.commands if c.action == m.DockingAction.DOCK]
    assert len(docks) == 2  # r2 docked by a manoeuvre of its own
    vehicles.close()


def test_an_amussel_that_slips_out_of_its_dock_fails_its_request_and_is_served_again(
    swarm: dict[str, Any],
) -> None:
    bus, ep = one_router(swarm)
    ns = swarm["ns"]
    vehicles = net.Vehicles(bus, ns, "amussel1", dock_s=0.2, charge_s=600.0, apads=("apad1",))
    vehicles.gps_for.add("apad1")
    start_broker(swarm, ep, "apad1", voters=["apad1"], policy="energy")
    up(swarm, bus, {"apad1"})
    net.request(bus, ns, "amussel1", "amussel1-r1")
    net.wait_for(
        "charging",
        lambda: net.state_of(bus, ns, "apad1", "amussel1-r1") == m.RequestState.CHARGING,
        30,
    )
    vehicles.docked = None  # out of the dock with no undock: no charge will ever come
    vehicles.charge_s = 1.0
    failed = net.wait_for(
        "the request fails",
        lambda: (
            (e := net.table(bus, ns, "apad1").get("amussel1-r1")) is not None
            and e.state == m.RequestState.FAILED
            and e
        ),
        30,
    )
    assert "not in dock" in failed.reason
    net.wait_for("served again", lambda: _served(bus, ns, "amussel1-r1"), 40)
    docks = [c for _a, c in vehicles.commands if c.action == m.DockingAction.DOCK]
    assert len(docks) == 2
    vehicles.close()


def test_malformed_votes_claims_and_steps_get_an_error_and_the_broker_lives_on(
    swarm: dict[str, Any],
) -> None:
    bus, ep = one_router(swarm)
    ns = swarm["ns"]
    start_broker(swarm, ep, "apad1", voters=["apad1"])
    up(swarm, bus, {"apad1"})
    # its main has declared everything once its first pass reports (liveliness comes first)
    net.wait_for(
        "its first pass",
        lambda: (
            "requests"
            in (
                _status_or_none(bus, ns, "apad1") or m.ServiceStatus.model_construct(detail={})
            ).detail
        ),
    )
    k = Keys(ns, "apad1")
    for key, payload in (
        (k.vote(), b"{not json"),
        (k.claim_cmd(), b'{"request_id": 5}'),
        (k.step_sync(), b"\xff\xfe"),
        (k.vote(), b'{"schema_version": 1}'),
    ):
        replies = list(bus.session.get(key, payload=payload, timeout=5.0))
        assert len(replies) == 1 and replies[0].err is not None, key
        why = replies[0].err.payload.to_bytes().decode()
        assert why and ("VoteAsk" in why or "ClaimCommand" in why or "StepSync" in why), why
    assert net.alive(bus, ns) == {"apad1"}
    net.request(bus, ns, "amussel1", "amussel1-r1")  # and it still works
    net.wait_for("it still takes requests", lambda: "amussel1-r1" in net.table(bus, ns, "apad1"))
