"""Several simulated aPads and the shore on one machine, as they would run over WiFi.

Each aPad is a whole vehicle stack (``apad-sim.toml``) under its own vehicle id around its own
embedded router; the shore (``shore-sim.toml``: a voting broker and the aMussels' agents) has
one too; the routers are joined in a full mesh, router to router, as over WiFi. One simulator
process, started with the first aPad, is the hardware of every aPad on one shared water
(scenario ``swarm``), so the aPads really race for the same aMussels.

``swarmdock up --apads N`` runs a fleet until Ctrl-C; ``swarmdock demo --apads N`` runs one,
lets the aMussels' own docking requests drive it, and checks every aPad docked its share.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import rerun as rr
from rich.console import Console

from swarmdock.dashboards.recorder import SwarmMapRecorder
from swarmdock.runtime.connect import connect
from swarmdock.schemas import messages as m
from swarmdock.schemas.errors import SwarmdockError
from swarmdock.schemas.keys import Keys
from swarmdock.swarm.registry import ACTIVE_STATES
from swarmdock.tools import wiring as wiring_mod
from swarmdock.tools.errors import StackError, WiringError
from swarmdock.tools.launcher import Stack, free_port, json_assignment

SHORE = "shore"
#: a fault's victims are restarted this long after it
FAULT_RESTART_S = 3.0


def apad_ids(n: int) -> list[str]:
    return [f"apad{i + 1}" for i in range(n)]


def amussel_ids(n_apads: int, per_apad: int) -> list[str]:
    """The ids the ``swarm`` scenario gives its aMussels."""
    return [f"amussel{i + 1}" for i in range(n_apads * per_apad)]


class Fleet:
    """The shore stack and one stack per aPad, started shore first, stopped all together."""

    def __init__(
        self,
        n_apads: int,
        *,
        per_apad: int = 2,
        namespace: str = "swarmdock",
        speed: float = 1.0,
        seed: int = 0,
        preset: str = "calm",
        spacing_m: float = 30.0,
        log_dir: Path | None = None,
        state_dir: Path | None = None,
        broker_args: Sequence[str] = (),
        amussel_args: Sequence[str] = (),
        shore_port: int = 0,
    ) -> None:
        if not 1 <= n_apads <= 8:
            raise WiringError(f"a fleet on one machine has 1..8 aPads (got {n_apads})")
        self.apads = apad_ids(n_apads)
        self.amussels = amussel_ids(n_apads, per_apad)
        voters = [*self.apads, SHORE]
        ports = [shore_port or free_port()] + [free_port() for _ in self.apads]
        endpoints = [f"tcp/127.0.0.1:{p}" for p in ports]

        def logs(name: str) -> Path | None:
            return log_dir / name if log_dir is not None else None

        scenario: dict[str, object] = {
            "apads": n_apads,
            "per_apad": per_apad,
            "preset": preset,
            "spacing_m": spacing_m,
        }
        self.shore = Stack(
            wiring_mod.load(wiring_mod.SHORE_SIM_WIRING),
            namespace=namespace,
            vehicle_id=SHORE,
            port=ports[0],
            voters=voters,
            state_dir=state_dir,
            log_dir=logs(SHORE),
            service_args={
                "broker": list(broker_args),
                "amussel": [
                    "--set",
                    json_assignment("amussels", self.amussels),
                    *amussel_args,
                ],
            },
        )
        sim = wiring_mod.load(wiring_mod.SIM_WIRING)
        self.vehicles: list[Stack] = []
        for i, vid in enumerate(self.apads):
            self.vehicles.append(
                Stack(
                    sim,
                    # the first aPad's stack hosts the one simulator of the shared water
                    services=None if i == 0 else [s for s in sim.services if s != "sim"],
                    namespace=namespace,
                    vehicle_id=vid,
                    port=ports[i + 1],
                    join=endpoints[: i + 1],  # the shore and every aPad before it: a mesh
                    voters=voters,
                    state_dir=state_dir,
                    log_dir=logs(vid),
                    service_args={
                        "sim": [
                            "--speed",
                            str(speed),
                            "--seed",
                            str(seed),
                            "--set",
                            "scenario=swarm",
                            "--set",
                            json_assignment("scenario_args", scenario),
                            "--set",
                            json_assignment("vehicles", self.apads),
                        ],
                        "broker": list(broker_args),
                    },
                )
            )

    @property
    def stacks(self) -> list[Stack]:
        return [self.shore, *self.vehicles]

    @property
    def endpoint(self) -> str:
        """The shore router: where an operator's tools connect."""
        return self.shore.endpoint

    def start(self) -> None:
        try:
            for stack in self.stacks:
                stack.start()
        except Exception:
            self.stop()
            raise

    def wait_alive(self, timeout_s: float) -> list[str]:
        """Every service of every stack alive; returns the missing ones as vehicle/service."""
        missing: list[str] = []
        for stack in self.stacks:
            missing += [f"{stack.keys.vehicle_id}/{s}" for s in stack.wait_alive(timeout_s)]
        return missing

    def dead(self) -> dict[str, int]:
        return {
            f"{stack.keys.vehicle_id}/{name}": code
            for stack in self.stacks
            for name, code in stack.dead().items()
        }

    def stop(self) -> dict[str, int]:
        codes: dict[str, int] = {}
        for stack in reversed(self.stacks):
            if stack.bus is not None or stack.procs:
                codes.update({f"{stack.keys.vehicle_id}/{n}": c for n, c in stack.stop().items()})
        return codes

    def __enter__(self) -> Fleet:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def describe(self) -> str:
        return json.dumps(
            {
                "shore": self.shore.endpoint,
                "apads": {v.keys.vehicle_id: v.endpoint for v in self.vehicles},
                "amussels": self.amussels,
            }
        )


@dataclass
class FleetLedger:
    """What the request events of a fleet run say, checked as they come: which aPad docked
    which aMussel, what was released, and any sign of two aPads holding one aMussel."""

    docked: dict[str, list[str]] = field(default_factory=dict)  # aPad -> aMussels, in order
    released: dict[str, list[str]] = field(default_factory=dict)
    docked_at_s: dict[str, float] = field(default_factory=dict)  # "aPad/aMussel" -> wall s
    adopted: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)
    #: an aMussel DOCKED at one aPad while it was still held in another's dock
    double_docked: list[str] = field(default_factory=list)
    #: one request CLAIMED by two aPads at the same epoch
    double_claims: list[str] = field(default_factory=list)
    #: (aPad, aMussel) pairs the simulator's own status of the aMussel showed docked: the
    #: world's truth, against which every DOCKED event is checked
    seen_docked: set[tuple[str, str]] = field(default_factory=set)
    _holder: dict[str, str] = field(default_factory=dict)  # aMussel -> aPad holding it now
    _claims: dict[tuple[str, int], str] = field(default_factory=dict)

    def on_event(self, ev: m.RequestEvent, t_s: float) -> str | None:
        """Record one event; returns a progress line worth printing, or None."""
        s, apad, mid = m.RequestState, ev.apad_id or "?", ev.amussel_id
        if ev.state == s.CLAIMED:
            first = self._claims.setdefault((ev.request_id, ev.epoch), apad)
            if first != apad:
                self.double_claims.append(f"{ev.request_id} epoch {ev.epoch}: {first}, {apad}")
            return f"{apad} claimed {ev.request_id} (dock {ev.dock_index})"
        if ev.state == s.DOCKED:
            holder = self._holder.get(mid)
            if holder is not None and holder != apad:
                self.double_docked.append(f"{mid}: {holder} and {apad}")
            if holder == apad:
                return None  # the same docking said again
            self._holder[mid] = apad
            self.docked.setdefault(apad, []).append(mid)
            self.docked_at_s[f"{apad}/{mid}"] = t_s
            if ev.reason == "docked in passing":
                self.adopted.append(f"{apad}/{mid}")
            return f"{apad} docked {mid} at dock {ev.dock_index} ({ev.reason or 'as claimed'})"
        if ev.state in (s.RELEASED, s.RELOCATED):
            if self._holder.get(mid) == apad:
                del self._holder[mid]
                self.released.setdefault(apad, []).append(mid)
                return f"{apad} released {mid}: {ev.reason}"
            return None
        if ev.state == s.FAILED:
            self.failed.append(f"{ev.request_id} ({apad}): {ev.reason}")
            return f"{apad} gave {ev.request_id} back: {ev.reason}"
        return None

    def on_status(self, st: m.AMusselStatus) -> None:
        if st.docked_to is not None:
            self.seen_docked.add((st.docked_to, st.amussel_id))

    def unconfirmed(self) -> list[str]:
        """DOCKED events the world never showed (an aMussel reported docked but not there)."""
        return [
            f"{apad}/{mid}"
            for apad, mids in self.docked.items()
            for mid in sorted(set(mids))
            if (apad, mid) not in self.seen_docked
        ]

    def done(self, apads: Sequence[str], per_apad: int, *, release: bool) -> bool:
        got = all(len(set(self.docked.get(a, []))) >= per_apad for a in apads)
        if not release:
            return got
        return got and all(
            set(self.released.get(a, [])) >= set(self.docked.get(a, [])) for a in apads
        )


def _wait_for_logs_at_shore(
    bus: Any, fleet: Fleet, ledger: FleetLedger, *, timeout_s: float
) -> dict[str, dict[str, Any]]:
    """Each broker's data-log figures, once the aPads forwarded one log per aMussel docked
    anywhere (or after ``timeout_s``): an aMussel uploads its log once, to the aPad it docks at
    first; the aPads forward to the shore."""
    want = len({mid for mids in ledger.docked.values() for mid in mids})
    deadline = time.monotonic() + timeout_s
    got: dict[str, dict[str, Any]] = {}
    while True:
        for vid in [*fleet.apads, SHORE]:
            try:
                st = bus.request(
                    Keys(fleet.shore.keys.namespace, vid).service_status("broker"),
                    m.ServiceStatus,
                    timeout_s=2.0,
                )
            except SwarmdockError:
                continue
            got[vid] = {
                k: st.detail.get(k, 0) for k in ("chunks_stored", "logs_forwarded", "forwarding")
            }
        if (
            sum(int(got.get(a, {}).get("logs_forwarded", 0)) for a in fleet.apads) >= want
            or time.monotonic() > deadline
        ):
            return got
        time.sleep(1.0)


def _tables(bus: Any, fleet: Fleet) -> dict[str, dict[str, m.RequestEvent]]:
    out: dict[str, dict[str, m.RequestEvent]] = {}
    for vid in [*fleet.apads, SHORE]:
        try:
            t = bus.request(
                Keys(fleet.shore.keys.namespace, vid).requests(), m.RequestTable, timeout_s=3.0
            )
        except SwarmdockError:
            continue
        out[vid] = {e.request_id: e for e in t.requests}
    return out


def _lost(tables: dict[str, dict[str, m.RequestEvent]]) -> list[str]:
    """Requests the swarm lost track of: known to one broker and not to another (after the
    run's anti-entropy), or held by an aPad whose broker's own table no longer has it."""
    known = set().union(*(set(t) for t in tables.values())) if tables else set()
    lost = [f"{rid}: unknown to {v}" for v, t in tables.items() for rid in sorted(known - set(t))]
    for t in tables.values():
        for rid, e in t.items():
            holder = e.apad_id
            if e.state in ACTIVE_STATES and holder in tables and rid not in tables[holder]:
                lost.append(f"{rid}: held by {holder}, which does not know it")
    return sorted(set(lost))


#: what each aPad's services say of their work, for the summary (and printed when a demo
#: fails: which aPad saw nothing, tracked nothing or never moved)
HEALTH: dict[str, tuple[str, ...]] = {
    "camera": ("frames",),
    "hue": ("frames", "found"),
    "nn": ("frames", "found"),
    "fusion": ("valid_cycles",),
    "docking": ("phase",),
    "motion": ("farthest_from_start_m", "turned_rad", "watchdog_tripped"),
}


def vehicle_health(bus: Any, fleet: Fleet, *, timeout_s: float = 2.0) -> dict[str, dict[str, Any]]:
    """Each aPad's :data:`HEALTH` figures from its services' statuses (a service that does not
    answer: ``None`` for its figures)."""
    out: dict[str, dict[str, Any]] = {}
    for vid in fleet.apads:
        keys = Keys(fleet.shore.keys.namespace, vid)
        row: dict[str, Any] = {}
        for service, fields in HEALTH.items():
            try:
                st = bus.request(keys.service_status(service), m.ServiceStatus, timeout_s=timeout_s)
                detail = st.detail
            except SwarmdockError:
                detail = {}
            row.update({f"{service}.{f}": detail.get(f) for f in fields})
        out[vid] = row
    return out


def run_fleet_demo(
    *,
    n_apads: int,
    per_apad: int,
    out: Path,
    seed: int,
    speed: float,
    preset: str,
    charge_s: float,
    timeout_s: float,
    console: Console,
    state_dir: Path | None = None,
    fault: Callable[[Fleet, m.RequestEvent], bool] | None = None,
) -> dict[str, object]:
    """Start a fleet; the aMussels (all low) ask for docking; every aPad's broker claims from
    the one shared request stream, docks, charges ``charge_s`` and releases. Ends when every
    aPad docked and released ``per_apad`` aMussels, or after ``timeout_s`` wall seconds."""
    out.mkdir(parents=True, exist_ok=True)
    fleet = Fleet(
        n_apads,
        per_apad=per_apad,
        speed=speed,
        seed=seed,
        preset=preset,
        log_dir=out / "logs",
        state_dir=state_dir,
        # charge for the demo's charge time, not to full (hours of simulated time)
        broker_args=["--set", f"max_charge_s={charge_s}"],
        # each docked aMussel uploads a 64 KiB log, which its aPad forwards to the shore
        amussel_args=[
            "--set",
            "request_below_soc=0.5",
            "--set",
            "upload_bytes=65536",
            "--set",
            "chunk_bytes=16384",
        ],
    )
    ledger = FleetLedger()
    t0 = time.monotonic()
    with fleet:
        console.print(
            f"[bold]swarmdock demo --apads {n_apads}[/]: shore router {fleet.endpoint}; "
            f"aPads {', '.join(fleet.apads)}; aMussels {', '.join(fleet.amussels)} "
            f"(logs in {out / 'logs'})"
        )
        bus = connect(fleet.endpoint)
        recorder: SwarmMapRecorder | None = None
        faulted_at: float | None = None
        try:
            keys = Keys(fleet.shore.keys.namespace)
            events = bus.subscribe(m.RequestEvent, keys.request_event_all(), latest_only=False)
            truth = bus.subscribe(m.AMusselStatus, keys.amussel_status_all(), latest_only=False)
            # the shore's view for the operator: the swarm map from what the vehicles report
            stream = rr.RecordingStream("swarmdock-fleet", recording_id=None)
            stream.save(str(out / "swarm.rrd"))
            recorder = SwarmMapRecorder(bus, keys, stream)
            missing = fleet.wait_alive(120.0)
            if missing:
                raise StackError(f"services not alive after 120 s: {', '.join(missing)}")
            console.print(f"  all services alive after {time.monotonic() - t0:.0f} s")
            while not ledger.done(fleet.apads, per_apad, release=True):
                if time.monotonic() - t0 > timeout_s:
                    console.print(f"[red]  timed out after {timeout_s:.0f} s[/]")
                    break
                dead = fleet.dead()
                if dead and faulted_at is None:
                    raise StackError(f"service(s) died: {dead}")
                if dead and time.monotonic() - faulted_at > FAULT_RESTART_S:  # type: ignore[operator]
                    # what the fault killed comes back, started from this (the main) thread:
                    # a child dies with the thread that started it (PR_SET_PDEATHSIG)
                    for stack in fleet.stacks:
                        for unit in stack.dead():
                            stack.restart(unit)
                            console.print(f"  restarted {stack.keys.vehicle_id}/{unit}")
                bus.wait(0.2)
                recorder.pump()
                for st in truth.take():
                    ledger.on_status(st.message)
                for got in events.take():
                    line = ledger.on_event(got.message, time.monotonic() - t0)
                    if line:
                        console.print(f"  [{time.monotonic() - t0:6.1f} s] {line}")
                    if fault is not None and faulted_at is None and fault(fleet, got.message):
                        # the fault suite's hook saw its moment and broke something: what
                        # died is restarted FAULT_RESTART_S later
                        faulted_at = time.monotonic()
        finally:
            bus.wait(2.0)  # the world's last statuses (1 Hz) confirm the last dockings
            for st in truth.take():
                ledger.on_status(st.message)
            logs = _wait_for_logs_at_shore(bus, fleet, ledger, timeout_s=30.0)
            health = vehicle_health(bus, fleet)
            if not ledger.done(fleet.apads, per_apad, release=True):
                console.print("  each aPad's services at the end:")
                for vid, row in health.items():
                    figures = ", ".join(f"{k} {v}" for k, v in row.items())
                    console.print(f"    {vid}: {figures}")
            # a request published a moment ago may not have reached every broker: ask again
            lost = _lost(_tables(bus, fleet))
            for _ in range(3):
                if not lost:
                    break
                time.sleep(2.0)
                lost = _lost(_tables(bus, fleet))
            if recorder is not None:
                recorder.pump()
                stream.flush()
                stream.disconnect()
            bus.close()
    summary: dict[str, object] = {
        "apads": fleet.apads,
        "amussels": fleet.amussels,
        "per_apad": per_apad,
        "ok": ledger.done(fleet.apads, per_apad, release=True)
        and not ledger.double_docked
        and not ledger.double_claims
        and not ledger.unconfirmed()
        and not lost,
        **{k: v for k, v in asdict(ledger).items() if not k.startswith("_") and k != "seen_docked"},
        "unconfirmed": ledger.unconfirmed(),
        "datalogs": logs,
        "vehicles": health,
        "requests_lost": lost,
        "seen_docked": sorted(f"{a}/{mid}" for a, mid in ledger.seen_docked),
        "wall_s": round(time.monotonic() - t0, 1),
        "sim_speed": speed,
        "seed": seed,
        "recording": str(out / "swarm.rrd"),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


__all__ = ["Fleet", "FleetLedger", "amussel_ids", "apad_ids", "run_fleet_demo"]
