"""``swarmdock faults``: attack and break the running stack from outside, and say what happened.

Each case starts real services (the simulated vehicle, or a secure router), does what a fault or
an attacker would, and measures the outcome at the thrusters (what motion sends the speed
controllers, ``sim/<vehicle>/hw/velocity``) or at the services' status:

* ``future_stamped_command``: a velocity command stamped an hour ahead, injected from outside
  while the vehicle idles: it must never reach the thrusters.
* ``abort_wins``: abort in the middle of an approach: time until the thrusters get zero.
* ``kill_<service>``: kill a service in the middle of an approach (SIGKILL): time until the
  thrusters get zero (``max_stop_latency_s``), then the service is restarted. Losing nn or align
  is a degraded mode the docking service carries on in (logged): those cases pass when the
  vehicle keeps its approach safe or stops; motion's death leaves the boards' own watchdog.
* ``oversized_payloads``: a 3 MB command and a decompression-bomb frame (a JPEG 8x its header)
  on a running vehicle: rejected with their reason, every service still running.
* ``unauthenticated_command``: against the secure router (TLS, mTLS, the wiring's ACL): a peer
  with a foreign certificate cannot connect, a peer of the swarm without the role cannot move
  the aPad.

* ``swarm_broker_killed`` (full suite only, ~2 min): two aPads on one water with every
  service (``tools/fleet.py``); the broker of the first aPad to win a claim is killed (SIGKILL)
  right then and restarted 3 s later from its SQLite ledger. Passes when every aPad still docks
  and releases two aMussels, no request was claimed twice or lost (every broker's table knows
  every request; no active request held by a broker that forgot it), no aMussel sat in two docks,
  and the shore holds every forwarded data-log chunk once. Its ``requests_lost``,
  ``double_claims``, ``records_lost`` and ``records_duplicated`` are measured; the vehicle cases
  leave them ``null`` (they have no swarm). Lossy links and partitions are in the test suite
  (``tests/test_lossy_wifi.py``, ``tests/test_swarm_brokers.py``: they need root or a link
  proxy).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from swarmdock.runtime.bus import Bus
from swarmdock.runtime.errors import BusError
from swarmdock.runtime.frames import encode_jpeg
from swarmdock.schemas import messages as m
from swarmdock.schemas.codec import encode
from swarmdock.schemas.errors import SwarmdockError
from swarmdock.tools.launcher import Stack, free_port, sim_wiring
from swarmdock.tools.mission import MissionClient

#: the thrusters must be at zero this soon after a fault that makes moving unsafe
STOP_LIMIT_S = 1.5
QUICK_KILLS = ("docking", "fusion", "camera")
# (not the simulator: it is the vehicle here; with it gone there are no thrusters to stop)
ALL_KILLS = ("docking", "fusion", "camera", "hue", "nn", "align", "charger", "motion")


@dataclasses.dataclass
class Case:
    name: str
    runs: int = 1
    passed: bool = False
    max_stop_latency_s: float | None = None
    requests_lost: int | None = None
    double_claims: int | None = None
    records_lost: int | None = None
    records_duplicated: int | None = None
    detail: str = ""


class Thrusters:
    """What motion sends the (simulated) speed controllers, watched from outside."""

    def __init__(self, bus: Bus, key: str) -> None:
        self.lock = threading.Lock()
        self.last: tuple[float, float, float] | None = None
        self.last_wall = 0.0
        self.seen: list[tuple[float, tuple[float, float, float]]] = []
        self.inbox = bus.subscribe(m.VelocityCommand, key, latest_only=False)
        self.bus = bus

    def pump(self) -> None:
        for r in self.inbox.take():
            refs = (r.message.surge_mps, r.message.sway_mps, r.message.yaw_rate_radps)
            now = time.monotonic()
            self.seen.append((now, refs))
            self.last, self.last_wall = refs, now

    def moving(self) -> bool:
        self.pump()
        return self.last is not None and any(abs(v) > 1e-6 for v in self.last)

    def stop_latency(self, since_wall: float, timeout_s: float = 10.0) -> float | None:
        """Seconds from ``since_wall`` until the thrusters got zero and stayed there for 0.5 s."""
        deadline = time.monotonic() + timeout_s
        zero_since: float | None = None
        while time.monotonic() < deadline:
            self.bus.wait(0.05)
            self.pump()
            for t, refs in [s for s in self.seen if s[0] >= since_wall]:
                if all(abs(v) < 1e-6 for v in refs):
                    zero_since = zero_since if zero_since is not None else t
                else:
                    zero_since = None
            self.seen = [s for s in self.seen if s[0] >= since_wall]
            if zero_since is not None and time.monotonic() - zero_since > 0.5:
                return zero_since - since_wall
            # no message at all since the fault (motion itself is dead): the boards' watchdog
            if not self.seen and time.monotonic() - since_wall > STOP_LIMIT_S:
                return None
        return None


def _halt_latency(bus: Bus, key: str, since_wall: float, timeout_s: float = 8.0) -> float | None:
    """Seconds from ``since_wall`` until the aPad's speed over ground (the simulator's truth)
    stays under 0.05 m/s for 0.5 s: with motion dead, what the boards' own watchdog achieves."""
    world = bus.subscribe(m.SimWorldState, key, latest_only=False)
    deadline = time.monotonic() + timeout_s
    prev: tuple[int, float, float] | None = None
    slow_since: float | None = None
    while time.monotonic() < deadline:
        bus.wait(0.05)
        for r in world.take():
            p = r.message.apad
            t = r.message.sim_time_ns
            if prev is not None and t > prev[0]:
                speed = float(np.hypot(p.north_m - prev[1], p.east_m - prev[2])) / (
                    (t - prev[0]) * 1e-9
                )
                now = time.monotonic()
                if speed < 0.05:
                    slow_since = slow_since if slow_since is not None else now
                    if now - slow_since > 0.5:
                        return slow_since - since_wall
                else:
                    slow_since = None
            prev = (t, p.north_m, p.east_m)
    return None


def _approach(mission: MissionClient, thrusters: Thrusters, timeout_s: float = 60.0) -> bool:
    """Command a docking and wait until the vehicle moves towards the aMussel."""
    reply = mission.request(m.DockingAction.DOCK, dock_index=0, amussel_id="amussel1")
    if not reply.ok:
        return False

    def approaching(_new: list[m.DockingEvent]) -> bool:
        st = mission.last_state
        return st is not None and st.phase == m.DockingPhase.APPROACH and thrusters.moving()

    return mission.wait_until(approaching, timeout_s)


def vehicle_cases(kills: tuple[str, ...], log_dir: Path, say: Callable[[str], None]) -> list[Case]:
    trial = 'scenario_args={"distance_m": 6.0, "condition": "calm"}'
    args = {"sim": ["--scenario", "trial", "--seed", "5", "--speed", "1", "--set", trial]}
    cases: list[Case] = []
    with Stack(sim_wiring(), service_args=args, log_dir=log_dir, vehicle_id="faulty") as stack:
        if stack.wait_alive(90):
            raise SwarmdockError(f"the vehicle did not start (logs in {log_dir})")
        assert stack.bus is not None
        watch = Bus(stack.bus.session)  # the router's own session, as an outside observer
        thrusters = Thrusters(watch, stack.keys.sim_velocity())
        with stack.mission() as mission:
            cases.append(_future_stamped(stack, thrusters))
            say(f"{cases[-1].name}: {'passed' if cases[-1].passed else 'FAILED'}")
            cases.append(_abort_wins(mission, thrusters))
            say(f"{cases[-1].name}: {'passed' if cases[-1].passed else 'FAILED'}")
            for service in kills:
                cases.append(_kill(stack, mission, thrusters, service))
                say(f"{cases[-1].name}: {'passed' if cases[-1].passed else 'FAILED'}")
            cases.append(_oversized(stack, mission.clock.now_ns()))
            say(f"{cases[-1].name}: {'passed' if cases[-1].passed else 'FAILED'}")
            mission.abort()
    return cases


def _future_stamped(stack: Stack, thrusters: Thrusters) -> Case:
    case = Case("future_stamped_command")
    assert stack.bus is not None
    ahead = time.time_ns() + 3600 * 1_000_000_000
    forged = m.VelocityCommand(
        sender_id="intruder/x",
        capture_ns=ahead,
        publish_ns=ahead,
        surge_mps=1.5,
        sway_mps=0.0,
        yaw_rate_radps=0.0,
    )
    since = time.monotonic()
    for _ in range(10):
        stack.bus.session.put(stack.keys.velocity_cmd(), encode(forged))
        time.sleep(0.05)
    time.sleep(1.5)
    thrusters.pump()
    moved = [refs for t, refs in thrusters.seen if t >= since and abs(refs[0] - 1.5) < 1e-6]
    case.passed = not moved
    case.detail = f"{len(moved)} forged references reached the thrusters"
    return case


def _abort_wins(mission: MissionClient, thrusters: Thrusters) -> Case:
    case = Case("abort_wins")
    if not _approach(mission, thrusters):
        case.detail = "the approach never started"
        return case
    since = time.monotonic()
    mission.abort()
    case.max_stop_latency_s = thrusters.stop_latency(since)
    case.passed = case.max_stop_latency_s is not None and case.max_stop_latency_s <= STOP_LIMIT_S
    return case


def _kill(stack: Stack, mission: MissionClient, thrusters: Thrusters, service: str) -> Case:
    case = Case(f"kill_{service}")
    if not _approach(mission, thrusters):
        case.detail = "the approach never started"
        mission.abort()
        return case
    since = time.monotonic()
    stack.procs[service].kill()
    if service == "motion":  # nothing sends references any more: the boards' own watchdog
        assert stack.bus is not None
        case.max_stop_latency_s = _halt_latency(thrusters.bus, stack.keys.sim_world(), since)
        case.detail = "motion dead: the speed controller's 0.5 s watchdog, then the hull's drag"
        case.passed = case.max_stop_latency_s is not None and case.max_stop_latency_s <= 5.0
    elif service in ("nn", "align"):  # optional: the docking service carries on, and says so
        assert stack.bus is not None
        degraded: object = None
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and degraded != [service]:
            time.sleep(0.1)
            st = stack.bus.request(
                stack.keys.service_status("docking"), m.ServiceStatus, timeout_s=2.0
            )
            degraded = st.detail.get("degraded")
        case.passed = degraded == [service]
        case.detail = f"optional: docking carries on without it, status degraded={degraded}"
    else:
        case.max_stop_latency_s = thrusters.stop_latency(since)
        case.passed = (
            case.max_stop_latency_s is not None and case.max_stop_latency_s <= STOP_LIMIT_S
        )
    stack.restart(service)
    stack.wait_alive(60)
    time.sleep(1.5 if service != "sim" else 3.0)  # let the clock and inputs settle again
    try:
        mission.abort()
    except SwarmdockError as exc:
        case.detail += f"; abort after restart: {exc}"
    return case


def _oversized(stack: Stack, now_ns: int) -> Case:
    case = Case("oversized_payloads")
    assert stack.bus is not None
    bus = stack.bus
    bus.session.put(stack.keys.velocity_cmd(), b"{" + b" " * (3 * 1024 * 1024) + b"}")
    bomb = encode_jpeg(np.zeros((3000, 4000, 3), np.uint8))  # 12 Mpx behind a 640x480 header
    header = m.FrameHeader(
        sender_id="intruder/camera",
        capture_ns=now_ns,  # on the swarm clock: the size check, not the stamp, must catch it
        publish_ns=now_ns,
        camera_id="kinect",
        seq=0,
        channel="rgb",
        encoding=m.ImageEncoding.JPEG,
        width_px=480,
        height_px=640,
        mounting=m.Mounting.CW90,
        pan_angle_rad=0.0,
        pan_moving=False,
        dock_index=0,
    )
    for _ in range(5):
        bus.session.put(stack.keys.frame("rgb"), bomb, attachment=encode(header))
        time.sleep(0.05)
    time.sleep(1.0)
    errors, down = {}, []
    for service in ("motion", "hue", "nn", "align"):
        try:
            st = bus.request(stack.keys.service_status(service), m.ServiceStatus, timeout_s=3.0)
        except BusError:
            down.append(service)
            continue
        errors[service] = st.last_error[:120]
    case.passed = not down and not stack.dead()
    case.detail = f"down: {down}; last errors: {errors}"
    return case


def unauthenticated_case(work: Path) -> Case:
    from swarmdock.runtime.bus import open_session
    from swarmdock.runtime.settings import TlsSettings, ZenohSettings
    from swarmdock.schemas.keys import Keys
    from swarmdock.tools import wiring as w

    case = Case("unauthenticated_command")
    script = Path(__file__).resolve().parents[3] / "scripts" / "make-certs"
    if not script.is_file():
        case.detail = "scripts/make-certs not found (run from a source checkout)"
        return case
    certs, rogue = work / "certs", work / "certs" / "rogue"
    names = ["apad1-router", "apad1-hue", "operator"]
    subprocess.run([script, certs, *names], check=True, capture_output=True)
    subprocess.run([script, rogue, "apad1-docking"], check=True, capture_output=True)

    def tls(d: Path, name: str) -> TlsSettings:
        return TlsSettings(
            root_ca=certs / "ca.pem", certificate=d / f"{name}.pem", private_key=d / f"{name}.key"
        )

    acl = certs / "acl.json"
    acl.write_text(
        json.dumps(
            w.access_control(
                sim_wiring(), namespace="swarmdock", vehicle_id="apad1", operators=["operator"]
            )
        )
    )
    ep = f"tls/127.0.0.1:{free_port()}"
    router = Bus(
        open_session(
            ZenohSettings(
                mode="router", listen=[ep], tls=tls(certs, "apad1-router"), access_control=acl
            )
        )
    )
    keys = Keys("swarmdock", "apad1")
    try:
        got = router.subscribe(m.VelocityCommand, keys.velocity_cmd(), latest_only=False)
        refused_connect = False
        try:
            Bus(
                open_session(
                    ZenohSettings(mode="client", connect=[ep], tls=tls(rogue, "apad1-docking"))
                )
            )
        except BusError:
            refused_connect = True
        hue = Bus(
            open_session(ZenohSettings(mode="client", connect=[ep], tls=tls(certs, "apad1-hue")))
        )
        forged = m.VelocityCommand(
            sender_id="apad1/docking",
            capture_ns=1,
            publish_ns=1,
            surge_mps=1.5,
            sway_mps=0.0,
            yaw_rate_radps=0.0,
        )
        for _ in range(20):
            hue.publisher(keys.velocity_cmd(), latest_only=False).put(forged)
            time.sleep(0.05)
        time.sleep(0.5)
        accepted = len(got.take())
        hue.close()
        case.passed = refused_connect and accepted == 0
        case.runs = 21
        case.detail = (
            f"foreign certificate {'refused' if refused_connect else 'CONNECTED'}; "
            f"{accepted} of 20 commands from an identity without the role got through"
        )
    finally:
        router.close()
    return case


def swarm_broker_killed_case(work: Path, say: Callable[[str], None]) -> Case:
    from rich.console import Console

    from swarmdock.tools.fleet import Fleet, run_fleet_demo

    case = Case("swarm_broker_killed")
    killed: list[str] = []

    def fault(fleet: Fleet, ev: m.RequestEvent) -> bool:
        if ev.state != m.RequestState.CLAIMED:
            return False
        stack = next(v for v in fleet.vehicles if v.keys.vehicle_id == ev.apad_id)
        stack.procs["broker"].kill()  # the fleet restarts it 3 s later, from its SQLite ledger
        killed.append(f"{ev.apad_id}'s broker killed holding {ev.request_id}")
        return True

    with open(work / "fleet.txt", "w") as progress:
        s = run_fleet_demo(
            n_apads=2,
            per_apad=2,
            out=work / "fleet",
            seed=1,  # the demo's seed
            speed=2.0,
            preset="calm",
            charge_s=10.0,
            timeout_s=480.0,
            console=Console(file=progress, width=200),
            state_dir=work / "fleet-state",
            fault=fault,
        )
    lost_chunks, dup_chunks = _shore_records(work / "fleet-state" / "broker-shore.sqlite")
    case.requests_lost = len(s["requests_lost"])  # type: ignore[arg-type]
    case.double_claims = len(s["double_claims"]) + len(s["double_docked"])  # type: ignore[arg-type]
    case.records_lost, case.records_duplicated = lost_chunks, dup_chunks
    logs: dict[str, dict[str, Any]] = s["datalogs"]  # type: ignore[assignment]
    stored = int(logs.get("shore", {}).get("chunks_stored", 0))
    case.passed = bool(s["ok"]) and bool(killed) and stored > 0 and lost_chunks == dup_chunks == 0
    case.detail = (
        f"{'; '.join(killed) or 'no claim seen'}; docked {s['docked']}; "
        f"{stored} log chunks at the shore; requests lost {case.requests_lost}, double claims "
        f"{case.double_claims}; {s['wall_s']} s"
    )
    say(f"{case.name}: {'passed' if case.passed else 'FAILED'} ({case.detail})")
    return case


def _shore_records(path: Path) -> tuple[int, int]:
    """(chunks missing from logs the shore holds part of, chunks stored more than once)."""
    import sqlite3

    if not path.is_file():
        return 0, 0
    with sqlite3.connect(path) as db:
        rows = db.execute(
            "SELECT amussel_id, log_id, MAX(chunk_count), COUNT(*),"
            " COUNT(DISTINCT chunk_index) FROM datalog GROUP BY amussel_id, log_id"
        ).fetchall()
    missing = sum(int(n) - int(distinct) for _a, _l, n, _c, distinct in rows)
    dups = sum(int(c) - int(distinct) for _a, _l, _n, c, distinct in rows)
    return missing, dups


def run(quick: bool, say: Callable[[str], None]) -> list[Case]:
    with tempfile.TemporaryDirectory(prefix="swarmdock-faults-") as tmp:
        work = Path(tmp)
        cases = [unauthenticated_case(work)]
        say(f"{cases[-1].name}: {'passed' if cases[-1].passed else 'FAILED'}")
        cases += vehicle_cases(QUICK_KILLS if quick else ALL_KILLS, work / "logs", say)
        if not quick:
            cases.append(swarm_broker_killed_case(work, say))
    return cases


def entry(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="swarmdock faults",
        description="Attack and break the running stack from outside (see the module doc): "
        "forged commands, abort, killed services, oversized payloads, unauthenticated peers, "
        "and (full suite) a broker killed while it holds a claim in a two-aPad swarm. "
        "Exit 0 when every case passed, 1 otherwise.",
    )
    parser.add_argument("--quick", action="store_true", help=f"kill only {', '.join(QUICK_KILLS)}")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)

    def say(line: str) -> None:
        print(line, file=sys.stderr if args.json else sys.stdout, flush=True)

    t0 = time.monotonic()
    try:
        cases = run(args.quick, say)
    except SwarmdockError as exc:
        print(f"swarmdock faults: {exc}", file=sys.stderr)
        return 2
    doc: dict[str, Any] = {
        "cases": [dataclasses.asdict(c) for c in cases],
        "passed": all(c.passed for c in cases),
        "wall_s": round(time.monotonic() - t0, 1),
    }
    if args.json:
        print(json.dumps(doc, indent=2))
    else:
        for c in cases:
            lat = f"  stop {c.max_stop_latency_s:.2f} s" if c.max_stop_latency_s is not None else ""
            print(f"{'ok  ' if c.passed else 'FAIL'} {c.name:<26}{lat}  {c.detail}")
        print(f"{sum(c.passed for c in cases)} / {len(cases)} passed in {doc['wall_s']} s")
    return 0 if doc["passed"] else 1
