"""``swarmdock bench swarm``: the swarm-level simulation, one run per scheduler.

N aPads and M aMussels in one lagoon (``swarmdock.swarm.world``), the docking manoeuvre a model
fitted to ``docs/mc_2026.json``; the brokers are the real service, one Zenoh session each (hosted
in one process, ``swarmdock host``), stepping in lockstep with the world over a Zenoh router.
Prints one JSON object (``--json``) or a table.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.progress import Progress
from rich.table import Table

from swarmdock.runtime.connect import connect
from swarmdock.runtime.errors import BusError
from swarmdock.schemas import messages as m
from swarmdock.schemas.keys import Keys
from swarmdock.swarm.amussel_model import AMusselParams
from swarmdock.swarm.registry import Registry
from swarmdock.swarm.swarmsim import SwarmSim, run
from swarmdock.swarm.world import DockingModel, SwarmWorld
from swarmdock.tools.argcheck import make_dir
from swarmdock.tools.launcher import free_port

SCHEDULERS = ("energy", "mdvrp", "auction", "none")
REPO = Path(__file__).resolve().parents[4]


def broker_command(
    endpoint: str,
    ns: str,
    apads: list[str],
    policy: str,
    state_dir: Path | None,
    *,
    voters: list[str] | None = None,
) -> list[str]:
    """One ``swarmdock host`` process with these aPads' brokers, each its own session; the
    claim quorum is ``voters`` (default: these aPads)."""
    cmd = [sys.executable, "-m", "swarmdock.tools", "host"]
    for i, a in enumerate(apads):
        if i:
            cmd.append("--")
        cmd += [
            "broker",
            "--mode",
            "client",
            "--connect",
            endpoint,
            "--namespace",
            ns,
            "--vehicle",
            a,
            "--clock",
            "sim",
            "--log-level",
            "warning",
            "--set",
            f"voters={json.dumps(voters or apads)}",
            "--set",
            f"policy={json.dumps(policy)}",
            "--set",
            "lockstep=true",
            "--set",
            "clock_max_jump_s=3600",
            "--set",
            "heartbeat_period_s=5",
            "--set",
            "lease_s=600",
            "--set",
            "backoff_s=300",
            # anti-entropy each simulated half hour (300 s would be a table exchange every
            # few lockstep steps; the lockstep loses no event to heal)
            "--set",
            "sync_s=1800",
        ]
        if state_dir is not None:
            cmd += ["--set", f"ledger={json.dumps(str(state_dir / f'{a}.sqlite'))}"]
    return cmd


def run_scheduler(policy: str, args: argparse.Namespace, progress: Any = None) -> dict[str, Any]:
    apads = [f"apad{i + 1}" for i in range(args.apads)]
    ns = f"swarmbench{os.getpid()}{policy}"
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    bus = connect(endpoint, router=True)
    model = DockingModel.from_mc(args.mc) if args.mc.is_file() else DockingModel()
    base = AMusselParams()
    params = dataclasses.replace(
        base,
        surface_w=base.surface_w * args.consumption_x,
        sink_w=base.sink_w * args.consumption_x,
    )
    world = SwarmWorld(
        apads, args.amussels, seed=args.seed, area_m=args.area_m, docking=model, params=params
    )
    sim = SwarmSim(bus, ns, world, step_s=args.step_s)
    keys = Keys(ns, apads[0])
    # the brokers in ``--broker-procs`` host processes (one Python each: 50 brokers' sessions
    # in one interpreter wait on one another for the GIL)
    k = max(1, min(args.broker_procs, len(apads)))
    procs = [
        subprocess.Popen(
            broker_command(endpoint, ns, apads[i::k], policy, None, voters=apads),
            env={**os.environ, "RERUN_ANALYTICS": "0"},
            stdout=subprocess.DEVNULL if args.json else None,
        )
        for i in range(k)
    ]
    try:
        watch = bus.watch_alive(f"{ns}/@alive/*/broker")
        deadline = time.monotonic() + 60.0
        while len(watch.alive()) < len(apads):
            if time.monotonic() > deadline or any(p.poll() is not None for p in procs):
                raise BusError(f"brokers did not come up ({len(watch.alive())}/{len(apads)})")
            sim.tick()
            time.sleep(0.05)
        for _ in range(3):  # one settled step before counting (the brokers' first pass)
            sim.tick()
            time.sleep(0.05)
        recorder = None
        if args.record is not None:
            import rerun as rr

            from swarmdock.dashboards.recorder import SwarmMapRecorder

            args.record.mkdir(parents=True, exist_ok=True)
            stream = rr.RecordingStream("swarmdock-swarm", recording_id=None)
            stream.save(str(args.record / f"swarm-{policy}.rrd"))
            recorder = SwarmMapRecorder(bus, keys, stream)
        wall_s = run(
            sim,
            brokers=len(apads),
            days=args.days,
            progress=progress,
            on_step=recorder.pump if recorder is not None else None,
        )
        if recorder is not None:
            recorder.rec.flush()
            recorder.rec.disconnect()
        statuses = _statuses(bus, keys, apads)
        tables = list(
            bus.request_all(f"{ns}/apad/*/broker/requests", m.RequestTable, timeout_s=5.0)
        )
    finally:
        for proc in procs:
            proc.terminate()
        for proc in procs:
            try:
                proc.wait(15)
            except subprocess.TimeoutExpired:
                proc.kill()
        bus.close()
    return summarise(policy, sim, world, statuses, tables, wall_s, args)


def _statuses(bus: Any, keys: Keys, apads: list[str]) -> list[m.ServiceStatus]:
    out = []
    for a in apads:
        with contextlib.suppress(BusError):
            out.append(
                bus.request(
                    keys.service_status("broker", vehicle_id=a), m.ServiceStatus, timeout_s=3.0
                )
            )
    return out


def overlapping_holds(statuses: list[m.ServiceStatus]) -> int:
    """Pairs of claims on one request held by two brokers at once (monotonic clock of this
    machine: every broker runs here)."""
    per_request: dict[str, list[tuple[int, int, str]]] = {}
    end_all = time.monotonic_ns()
    for st in statuses:
        for rid, start, end in st.detail.get("hold_intervals", []):
            per_request.setdefault(rid, []).append((start, end or end_all, st.vehicle_id))
    n = 0
    for spans in per_request.values():
        for i, (s1, e1, a1) in enumerate(spans):
            for s2, e2, a2 in spans[i + 1 :]:
                if a1 != a2 and s1 < e2 and s2 < e1:
                    n += 1
    return n


def summarise(
    policy: str,
    sim: SwarmSim,
    world: SwarmWorld,
    statuses: list[m.ServiceStatus],
    tables: list[m.RequestTable],
    wall_s: float,
    args: argparse.Namespace,
) -> dict[str, Any]:
    reg = Registry()
    for t in tables:
        for ask in t.asks:
            reg.on_request(ask, 0)
        for ev in t.requests:
            reg.on_event(ev, 0)
    for ev in sim.stats.states.values():
        reg.on_event(ev, 0)
    counts = reg.counts()
    rounds = [x for st in statuses for x in st.detail.get("claim_round_ms", [])]
    lat = sim.stats.request_to_claim_sim_s
    sim_s = args.days * 86400.0
    return {
        "name": policy,
        "amussels_alive_end": sum(1 for a in world.amussels.values() if a.alive),
        "critical_battery_hours": round(
            sum(a.critical_s for a in world.amussels.values()) / 3600.0, 2
        ),
        "energy_moved_wh": round(world.energy_moved_wh, 2),
        "requests_published": len(sim.stats.published_requests),
        "requests_served": counts.get("released", 0) + counts.get("relocated", 0),
        "requests_relocated": counts.get("relocated", 0),
        "requests_expired": counts.get("expired", 0),
        "requests_open_end": sum(
            v
            for k, v in counts.items()
            if k not in ("released", "relocated", "expired", "cancelled")
        ),
        "double_claims": world.double_dock_commands + overlapping_holds(statuses),
        "lost_requests": len(sim.stats.published_requests - set(reg.entries)),
        "apad_distance_km": round(sum(a.travelled_m for a in world.apads.values()) / 1000, 2),
        "apad_stranded_hours": round(sum(a.empty_s for a in world.apads.values()) / 3600, 2),
        "speedup_vs_real_time": round(sim_s / wall_s, 1) if wall_s > 0 else None,
        "step_timeouts": sim.stats.step_timeouts,
        "claim_latency_ms": _pcts(rounds),
        "request_to_claim_sim_s": _pcts(lat),
        "timeline": [list(t) for t in sim.stats.timeline],
    }


def _pcts(xs: list[float]) -> dict[str, float | int | None]:
    if not xs:
        return {"p50": None, "p99": None, "n": 0}
    a = np.asarray(xs)
    return {
        "p50": round(float(np.percentile(a, 50)), 2),
        "p99": round(float(np.percentile(a, 99)), 2),
        "n": len(xs),
    }


def plot(results: list[dict[str, Any]], path: Path, *, title: str) -> None:
    """Alive and below-critical aMussels and the mean battery over time, one line per
    scheduler (as the paper's battery figures, swarm-wide)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6), sharex=True)
    for r in results:
        t = np.array(r["timeline"], dtype=float)
        if not len(t):
            continue
        days = t[:, 0] / 24.0
        axes[0].plot(days, t[:, 1], label=r["name"])
        axes[1].plot(days, t[:, 2], label=r["name"])
        axes[2].plot(days, 100.0 * t[:, 3], label=r["name"])
    for ax, label in zip(
        axes, ["aMussels alive", "aMussels below 10 %", "mean battery (%)"], strict=True
    ):
        ax.set_xlabel("simulated days")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def swarm_entry(argv: list[str]) -> int:
    p = argparse.ArgumentParser(
        prog="swarmdock bench swarm",
        description="Swarm-level simulation: aPads and aMussels in one lagoon, the real brokers "
        "in lockstep, one run per scheduler; prints each scheduler's figures.",
    )
    p.add_argument("--days", type=float, default=7.0, help="simulated days per scheduler (7)")
    p.add_argument("--seed", type=int, default=2026)
    p.add_argument("--apads", type=int, default=5)
    p.add_argument("--amussels", type=int, default=120)
    p.add_argument("--area-m", type=float, default=1500.0, help="side of the square lagoon (m)")
    p.add_argument(
        "--consumption-x",
        type=float,
        default=1.0,
        help="scale the aMussels' power draw (1: 0.15 W surfaced, 0.05 W sunk; 12 Wh pack)",
    )
    p.add_argument("--step-s", type=float, default=120.0, help="simulated seconds per step (120)")
    p.add_argument("--schedulers", nargs="+", choices=SCHEDULERS, default=list(SCHEDULERS))
    p.add_argument(
        "--mc",
        type=Path,
        default=REPO / "docs" / "mc_2026.json",
        help="docking Monte Carlo JSON the manoeuvre model is fitted to",
    )
    p.add_argument(
        "--broker-procs",
        type=int,
        default=1,
        help="host processes the brokers are spread over (default 1; 2+ for 50 aPads)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", type=Path, help="write a PNG of batteries over time per scheduler")
    p.add_argument(
        "--record",
        type=Path,
        metavar="DIR",
        help="write a rerun recording of each run's swarm map (DIR/swarm-<scheduler>.rrd; "
        "the speed-up figure then includes the recording)",
    )
    args = p.parse_args(argv)
    if args.days <= 0 or args.apads < 1 or args.amussels < 1 or args.step_s <= 0:
        p.error("--days, --step-s must be > 0 and --apads, --amussels >= 1")
    if args.plot is not None:
        make_dir(p, args.plot.parent, "--plot")
    if args.record is not None:
        make_dir(p, args.record, "--record")
    console = Console(stderr=True)
    results = []
    t0 = time.monotonic()
    with Progress(console=console, transient=args.json) as bar:
        for policy in args.schedulers:
            task = bar.add_task(f"{policy}: {args.days:g} d", total=1.0)
            try:
                results.append(
                    run_scheduler(
                        policy, args, progress=lambda f, t=task: bar.update(t, completed=f)
                    )
                )
            except BusError as exc:
                console.print(f"[red]swarmdock bench swarm: {policy}: {exc}")
                return 1
    doc = {
        "days": args.days,
        "seed": args.seed,
        "apads": args.apads,
        "amussels": args.amussels,
        "step_s": args.step_s,
        "area_m": args.area_m,
        "consumption_x": args.consumption_x,
        "wall_s": round(time.monotonic() - t0, 1),
        "schedulers": results,
        "speedup_vs_real_time": min(r["speedup_vs_real_time"] or 0 for r in results),
        "claim_latency_ms": _pcts([])
        if not results
        else max(
            (r["claim_latency_ms"] for r in results if r["claim_latency_ms"]["n"]),
            key=lambda d: d["p99"] or 0,
            default=_pcts([]),
        ),
    }
    if args.plot is not None:
        plot(
            results,
            args.plot,
            title=f"{args.apads} aPads x {args.amussels} aMussels, seed {args.seed}",
        )
        console.print(f"wrote {args.plot}")
    if args.json:
        print(json.dumps(doc, indent=2))
        return 0
    table = Table(title=f"swarm, {args.apads} aPads x {args.amussels} aMussels, {args.days:g} d")
    cols = [
        "name",
        "amussels_alive_end",
        "critical_battery_hours",
        "energy_moved_wh",
        "requests_served",
        "requests_expired",
        "double_claims",
        "lost_requests",
        "speedup_vs_real_time",
    ]
    for c in cols:
        table.add_column(c)
    for r in results:
        table.add_row(*[str(r[c]) for c in cols])
    Console().print(table)
    print(f"quorum claim round (ms): {doc['claim_latency_ms']}")
    return 0
