"""Zenoh TLS with mutual authentication and the access control generated from the wiring, against
a real router: a peer without a certificate of the swarm's CA cannot connect, and an
authenticated peer without the role cannot command the aPad."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from swarmdock.runtime.bus import Bus, open_session
from swarmdock.runtime.errors import BusError
from swarmdock.runtime.settings import TlsSettings, ZenohSettings
from swarmdock.schemas import messages as m
from swarmdock.schemas.keys import Keys
from swarmdock.tools import wiring as w
from swarmdock.tools.launcher import free_port, sim_wiring

from .conftest import heavy, wait_for

ROOT = Path(__file__).resolve().parents[1]
NAMES = ["apad1-router", "apad2-router", "apad2-broker", "operator"] + [
    f"apad1-{s}" for s in sim_wiring().services
]


@pytest.fixture(scope="module")
def certs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    good = tmp_path_factory.mktemp("certs")
    subprocess.run([ROOT / "scripts" / "make-certs", good, *NAMES], check=True, capture_output=True)
    rogue = good / "rogue"  # a certificate from another authority
    subprocess.run([ROOT / "scripts" / "make-certs", rogue, "apad1-docking"], check=True)
    return good


def tls(certs: Path, name: str, ca: Path | None = None) -> TlsSettings:
    return TlsSettings(
        root_ca=certs / "ca.pem" if ca is None else ca,
        certificate=certs / f"{name}.pem",
        private_key=certs / f"{name}.key",
    )


@pytest.fixture(scope="module")
def secure_router(certs: Path) -> Any:
    endpoint = f"tls/127.0.0.1:{free_port()}"
    acl = certs / "acl.json"
    doc = w.access_control(
        sim_wiring(), namespace="swarmdock", vehicle_id="apad1", operators=["operator"]
    )
    acl.write_text(json.dumps(doc))
    router = Bus(
        open_session(
            ZenohSettings(
                mode="router", listen=[endpoint], tls=tls(certs, "apad1-router"), access_control=acl
            )
        )
    )
    yield endpoint
    router.close()


def client(certs: Path, endpoint: str, name: str, **kw: Any) -> Bus:
    return Bus(
        open_session(ZenohSettings(mode="client", connect=[endpoint], tls=tls(certs, name, **kw)))
    )


def velocity(surge_mps: float) -> m.VelocityCommand:
    return m.VelocityCommand(
        sender_id="apad1/docking",
        capture_ns=1,
        publish_ns=1,
        surge_mps=surge_mps,
        sway_mps=0.0,
        yaw_rate_radps=0.0,
    )


def test_a_peer_without_a_swarm_certificate_cannot_connect(certs: Path, secure_router: str) -> None:
    with pytest.raises(BusError, match="cannot open Zenoh session"):
        client(certs / "rogue", secure_router, "apad1-docking", ca=certs / "ca.pem")
    no_cert = ZenohSettings(
        mode="client",
        connect=[secure_router],
        extra={"transport/link/tls": json.dumps({"root_ca_certificate": str(certs / "ca.pem")})},
    )
    with pytest.raises(BusError, match="cannot open Zenoh session"):
        open_session(no_cert)


def test_only_the_docking_identity_moves_the_apad(certs: Path, secure_router: str) -> None:
    keys = Keys("swarmdock", "apad1")
    watcher = client(certs, secure_router, "operator")  # listens from its own session
    operator = client(certs, secure_router, "operator")
    docking = client(certs, secure_router, "apad1-docking")
    hue = client(certs, secure_router, "apad1-hue")
    try:
        got = watcher.subscribe(m.VelocityCommand, keys.velocity_cmd(), latest_only=False)
        heard = threading.Event()

        def probe() -> bool:  # routes are set up asynchronously: the real one gets through
            docking.publisher(keys.velocity_cmd(), latest_only=False).put(velocity(0.1))
            return watcher.wait(0.2) and any(r.message.surge_mps == 0.1 for r in got.take())

        assert any(probe() for _ in range(50)), "the docking service's command never arrived"
        # forged commands from an authenticated peer without the role, then a real one
        hue.publisher(keys.velocity_cmd(), latest_only=False).put(velocity(1.5))
        operator.publisher(keys.velocity_cmd(), latest_only=False).put(velocity(1.4))
        docking.publisher(keys.velocity_cmd(), latest_only=False).put(velocity(0.2))
        seen: list[float] = []
        while not heard.is_set() and watcher.wait(5.0):
            seen += [r.message.surge_mps for r in got.take()]
            if 0.2 in seen:
                heard.set()
        assert heard.is_set() and 1.5 not in seen and 1.4 not in seen, seen
    finally:
        for b in (hue, docking, operator, watcher):
            b.close()


def test_only_the_operator_and_its_owner_reach_the_docking_commands(
    certs: Path, secure_router: str
) -> None:
    keys = Keys("swarmdock", "apad1")
    docking = client(certs, secure_router, "apad1-docking")
    operator = client(certs, secure_router, "operator")
    hue = client(certs, secure_router, "apad1-hue")
    try:
        state = m.DockingState(sender_id="apad1/docking", capture_ns=1, publish_ns=1, phase="idle")  # type: ignore[arg-type]
        reply = m.DockingReply(
            sender_id="apad1/docking",
            capture_ns=1,
            publish_ns=1,
            ok=True,
            code="ok",
            message="",
            state=state,  # type: ignore[arg-type]
        )
        docking.serve(keys.docking_command(), lambda _payload: reply)
        answered = None
        for _ in range(50):
            try:
                answered = operator.request(keys.docking_command(), m.DockingReply, timeout_s=0.2)
                break
            except BusError:
                continue
        assert answered is not None and answered.ok
        with pytest.raises(BusError, match="no reply"):
            hue.request(keys.docking_command(), m.DockingReply, timeout_s=1.0)
    finally:
        for b in (hue, operator, docking):
            b.close()


def test_the_acl_grants_each_service_exactly_its_wiring() -> None:
    doc = w.access_control(sim_wiring(), namespace="ns", vehicle_id="v7", operators=["op"])
    rules = {r["id"]: r for r in doc["rules"]}  # type: ignore[union-attr, index]
    assert rules["hue-publishes"]["key_exprs"] == [
        "ns/apad/v7/detection/hue",
        "ns/apad/v7/service/hue/heartbeat",
    ]
    assert "ns/apad/v7/cmd/velocity" in rules["docking-publishes"]["key_exprs"]
    assert not any(
        "cmd/velocity" in k
        for r in doc["rules"]  # type: ignore[union-attr]
        if r["id"] != "docking-publishes" and "put" in r["messages"]
        for k in r["key_exprs"]
    )
    subjects = {s["id"]: s["cert_common_names"] for s in doc["subjects"]}  # type: ignore[union-attr, index]
    assert subjects["docking"] == ["v7-docking"] and subjects["operators"] == ["op"]
    assert doc["default_permission"] == "deny"


@heavy  # a whole vehicle docking at 3x real time: never beside another heavy test
def test_a_whole_vehicle_runs_secure_and_docks(certs: Path, tmp_path: Path) -> None:
    from swarmdock.tools.launcher import Stack

    trial = 'scenario_args={"distance_m": 2.0, "condition": "calm"}'
    args = {"sim": ["--scenario", "trial", "--seed", "3", "--speed", "3", "--set", trial]}
    with Stack(sim_wiring(), secure=certs, log_dir=tmp_path, service_args=args) as stack:
        assert stack.endpoint.startswith("tls/")
        assert stack.wait_alive(90) == [], (tmp_path / "docking.log").read_text()[-2000:]
        with stack.mission() as mission:  # the operator's identity
            assert mission.status().phase == m.DockingPhase.IDLE
            result = mission.dock("amussel1", 0, timeout_s=120)
            assert result.outcome == "docked", (tmp_path / "docking.log").read_text()[-3000:]

        def health(service: str, identity: str) -> int:
            t = stack.tls(identity)
            assert t is not None
            sets = [
                f"zenoh.tls.{f}={getattr(t, f)}" for f in ("root_ca", "certificate", "private_key")
            ]
            cmd = [sys.executable, "-m", "swarmdock.tools", "health", service, "--mode", "client"]
            cmd += ["--connect", stack.endpoint, "--timeout", "2"]
            for a in sets:
                cmd += ["--set", a]
            return subprocess.run(cmd, capture_output=True, timeout=60).returncode

        assert health("hue", "hue") == 0  # its own health check, with its own identity
        assert health("hue", "nn") == 1  # another identity may not ask it
        assert stack.bus is not None
        for service in stack.services:  # each one answers its status through the ACL
            st = stack.bus.request(stack.keys.service_status(service), m.ServiceStatus, timeout_s=5)
            assert st.state == m.ServiceState.RUNNING

        # the ACL lets the dock boards' status reach the fusion too (its IMU check leaves out
        # the aMussel now held in front of the camera): no silently missing input
        def held_left_out() -> int:
            assert stack.bus is not None
            st = stack.bus.request(
                stack.keys.service_status("fusion"), m.ServiceStatus, timeout_s=5
            )
            return int(st.detail.get("imu_check_held", 0))

        assert wait_for(lambda: held_left_out() > 0, 15)


def test_secure_mode_names_missing_certificates(tmp_path: Path) -> None:
    from swarmdock.tools.errors import WiringError
    from swarmdock.tools.launcher import Stack

    with pytest.raises(WiringError, match="scripts/make-certs"):
        Stack(sim_wiring(), secure=tmp_path)


def test_the_generated_router_config_is_one_zenoh_runs(certs: Path) -> None:
    import zenoh

    doc = w.router_config(
        w.load(w.REAL_WIRING),
        namespace="swarmdock",
        vehicle_id="apad1",
        operators=["operator"],
        certs=str(certs),
        members=["apad2-router", "shore-router"],  # Zenoh takes the members' rules too
    )
    endpoint = f"tls/127.0.0.1:{free_port()}"
    doc["listen"] = {"endpoints": [endpoint]}  # the deployment listens on 0.0.0.0:7447
    router = zenoh.open(zenoh.Config.from_json5(json.dumps(doc)))
    try:
        operator = client(certs, endpoint, "operator")  # an identity of the swarm gets in
        operator.close()
        with pytest.raises(BusError):
            client(certs / "rogue", endpoint, "apad1-docking", ca=certs / "ca.pem")
    finally:
        router.close()  # type: ignore[no-untyped-call]


def test_swarm_members_bring_the_protocol_in_and_nothing_else(certs: Path) -> None:
    """apad1's secure router joined by apad2's router, whose own access control is off (a
    member misconfigured or taken over): apad1's rules for the member alone decide. The swarm
    protocol crosses both ways (a request event, a vote); a velocity command for apad1, its
    docking command and a liveliness token in apad1's name from the other side do not."""
    ns = "swarmdock"
    k1, k2 = Keys(ns, "apad1"), Keys(ns, "apad2")
    ep1, ep2 = f"tls/127.0.0.1:{free_port()}", f"tls/127.0.0.1:{free_port()}"
    acl = certs / "acl-members.json"
    doc = w.access_control(
        sim_wiring(),
        namespace=ns,
        vehicle_id="apad1",
        operators=["operator"],
        members=["apad2-router"],
    )
    acl.write_text(json.dumps(doc))
    r1 = Bus(
        open_session(
            ZenohSettings(
                mode="router", listen=[ep1], tls=tls(certs, "apad1-router"), access_control=acl
            )
        )
    )
    r2 = Bus(
        open_session(
            ZenohSettings(
                mode="router", listen=[ep2], connect=[ep1], tls=tls(certs, "apad2-router")
            )
        )
    )
    broker1 = client(certs, ep1, "apad1-broker")
    other = client(certs, ep2, "apad2-broker")  # on the member's side
    try:
        events = broker1.subscribe(m.RequestEvent, k1.request_event_all(), latest_only=False)
        event = m.RequestEvent(
            sender_id="apad2/broker",
            capture_ns=1,
            publish_ns=1,
            request_id="amussel3-r1",
            amussel_id="amussel3",
            state=m.RequestState.OPEN,
        )

        def event_crossed() -> bool:
            other.publisher(k2.request_event("amussel3-r1"), latest_only=False).put(event)
            return broker1.wait(0.2) and bool(events.take())

        assert any(event_crossed() for _ in range(50)), "the request event never crossed"
        vote = m.VoteReply(
            sender_id="apad2/broker", capture_ns=1, publish_ns=1, voter="apad2",
            request_id="amussel3-r1", granted=True,
        )  # fmt: skip
        other.serve(k2.vote(), lambda _payload: vote)
        answered = None
        for _ in range(50):
            try:
                answered = broker1.request(k2.vote(), m.VoteReply, timeout_s=0.2)
                break
            except BusError:
                continue
        assert answered is not None and answered.granted, "apad2's vote never came back"

        # and nothing else: observed inside apad1's router itself
        forged = r1.subscribe(m.VelocityCommand, k1.velocity_cmd(), latest_only=False)
        asked = [0]

        def on_dock(_payload: bytes) -> m.DockingReply:
            asked[0] += 1
            return m.DockingReply(
                sender_id="apad1/docking",
                capture_ns=1,
                publish_ns=1,
                ok=True,
                code="ok",  # type: ignore[arg-type]
            )

        r1.serve(k1.docking_command(), on_dock)
        watch = r1.watch_alive(k1.alive_all())
        for _ in range(20):
            other.publisher(k1.velocity_cmd(), latest_only=False).put(velocity(1.5))
        with pytest.raises(BusError):
            other.request(k1.docking_command(), m.DockingReply, timeout_s=1.0)
        other.declare_alive(k1.alive("docking"))  # "apad1's docking is up"
        other.declare_alive(k2.alive("broker"))  # its own: let through (the control)
        assert watch.wait_for(k2.alive("broker"), present=True, timeout_s=5.0)
        time.sleep(0.5)
        assert forged.take() == [] and asked[0] == 0
        assert k1.alive("docking") not in watch.alive()
    finally:
        for b in (other, broker1, r2, r1):
            b.close()
