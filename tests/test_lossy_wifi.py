"""Lossy WiFi: the two aPads' and the shore's brokers as separate hosts (network namespaces on
a bridge), each link dropping 10 % of its packets each way with nftables, then one aPad cut off
for 35 s. Requests are served with no double claim and none lost; the cut-off aPad catches up
after the heal. Needs root and nft (see tests/netns.py)."""

from __future__ import annotations

import itertools
import os
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from swarmdock.runtime.bus import Bus, open_session
from swarmdock.runtime.settings import ZenohSettings
from swarmdock.schemas import messages as m
from swarmdock.tools.launcher import free_port
from tests import netns
from tests import swarmnet as net

WHY_NOT = netns.why_not()
pytestmark = pytest.mark.skipif(bool(WHY_NOT), reason=WHY_NOT or "-")

VOTERS = ["apad1", "apad2", "shore"]
#: each link's loss each way, in %; SWARMDOCK_LOSS_PERCENT=20 or 30 runs the same by hand
LOSS = int(os.environ.get("SWARMDOCK_LOSS_PERCENT", "10"))
#: with 10 % loss each way a vote round can wait seconds on TCP retransmissions (backing off
#: from 200 ms): a 15 s claim lease renewed every 5 s with 3 s vote rounds rides that out; the
#: Zenoh session lease (10 s default) stays
BROKER = {
    "lease_s": 15.0,
    "rate_hz": 5.0,
    "backoff_s": 0.5,
    "sync_s": 2.0,
    "vote_timeout_s": 3.0,
    "listen_first_s": 1.0,
    "policy": "energy",
}


@pytest.fixture
def lan(tmp_path: Path) -> Iterator[dict[str, Any]]:
    tag = f"w{os.getpid() % 1000}"
    made: dict[str, Any] = {"procs": [], "buses": [], "tmp": tmp_path, "ns": f"lossy{tag}"}
    lan = netns.Lan(tag, subnet=77 * 256 + os.getpid() % 200)
    made["lan"] = lan
    try:
        yield made
    finally:
        for p in made["procs"]:
            net.kill(p, 15)
        for b in made["buses"]:
            b.close()
        lan.close()


def _broker(host: netns.Host, gateway: str, vehicle: str, ns: str, tmp: Path) -> Any:
    return net.spawn(
        "broker",
        gateway,
        vehicle,
        ns,
        tmp / f"{vehicle}.log",
        wrap=host.wrap,
        **BROKER,
        voters=VOTERS,
        voter_only=vehicle == "shore",
        ledger=str(tmp / f"{vehicle}.sqlite"),
    )


def _state(bus: Bus, ns: str, rid: str) -> dict[str, m.RequestState]:
    """Each reachable broker's state of ``rid``."""
    out = {}
    for v in VOTERS:
        e = net.table(bus, ns, v).get(rid)
        if e is not None:
            out[v] = e.state
    return out


@pytest.mark.timeout(600)  # ~60-80 s at 10 % loss; far longer at 20-30 % (by hand)
def test_lossy_links_and_a_long_partition_lose_no_request_and_never_double_claim(
    lan: dict[str, Any],
) -> None:
    ns, tmp, nets = lan["ns"], lan["tmp"], lan["lan"]
    gateway = f"tcp/{nets.gateway}:{free_port()}"
    root = Bus(open_session(ZenohSettings(mode="router", listen=[gateway], extra=net.NO_GOSSIP)))
    side = net.client(gateway)
    lan["buses"] += [side, root]
    hosts = {v: nets.host(v) for v in VOTERS}
    for h in hosts.values():
        h.loss(LOSS)
    vehicles = net.Vehicles(side, ns, "amussel1", dock_s=0.5, charge_s=3.0)
    vehicles.gps_for |= {"apad1", "apad2"}
    for v, h in hosts.items():
        lan["procs"].append(_broker(h, gateway, v, ns, tmp))
    net.wait_for("three brokers over lossy links", lambda: net.alive(side, ns) == set(VOTERS), 60)

    served: list[str] = []
    for k in (1, 2):  # 10 % loss each way on every link
        rid = f"amussel1-r{k}"
        net.request(side, ns, "amussel1", rid)

        def released(rid: str = rid) -> bool:
            return m.RequestState.RELEASED in _state(side, ns, rid).values()

        net.wait_for(f"{rid} released", released, 90)
        served.append(rid)

    # apad1 cut off for 35 s (longer than every lease); the majority serves on without it
    hosts["apad1"].loss(100)
    net.wait_for("apad1 gone", lambda: "apad1" not in net.alive(side, ns), 40)
    cut_at = time.monotonic()
    net.request(side, ns, "amussel1", "amussel1-r3")
    net.wait_for(
        "r3 released by apad2",
        lambda: _state(side, ns, "amussel1-r3").get("apad2") == m.RequestState.RELEASED,
        90,
    )
    time.sleep(max(0.0, 35.0 - (time.monotonic() - cut_at)))
    hosts["apad1"].loss(LOSS)
    net.wait_for("apad1 back", lambda: "apad1" in net.alive(side, ns), 60)
    net.wait_for(
        "apad1 learns what was served while it was away",
        lambda: _state(side, ns, "amussel1-r3").get("apad1") == m.RequestState.RELEASED,
        60,
    )

    # nothing lost: every request ended released in every broker's table
    for rid in [*served, "amussel1-r3"]:

        def everywhere(rid: str = rid) -> bool:  # a lossy query may go unanswered: ask again
            states = _state(side, ns, rid)
            return set(states) == set(VOTERS) and set(states.values()) == {m.RequestState.RELEASED}

        net.wait_for(f"{rid} released in every broker's table", everywhere, 30)
    # never two holders at once (the processes share the machine's monotonic clock)
    holds: list[tuple[str, str, int, int]] = []
    for v in ("apad1", "apad2"):
        for rid, start, end in net.status(side, ns, v).detail["hold_intervals"]:
            holds.append((rid, v, start, end or time.monotonic_ns()))
    for rid in {h[0] for h in holds}:
        spans = sorted((s, e, v) for r, v, s, e in holds if r == rid)
        for (_s1, e1, v1), (s2, _e2, v2) in itertools.pairwise(spans):
            assert e1 <= s2, f"{rid}: {v1} and {v2} held it at once: {spans}"
    docks = [c for _a, c in vehicles.commands if c.action == m.DockingAction.DOCK]
    assert len(docks) >= 3  # each request was docked (a refused resend may add one)
    vehicles.close()
