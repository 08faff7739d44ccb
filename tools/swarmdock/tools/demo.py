"""``swarmdock demo``: the main job, end to end, on the embedded default.

Starts the simulator and every vehicle service as its own process around an embedded Zenoh
router; an aPad with aMussels out of view around it docks them one after another into all four
docks, lets them charge, undocks them, and ends with a summary per attempt (outcome, time,
retries) and a rerun recording.

With ``--apads N`` (N > 1) it runs a swarm on one water instead (tools/fleet.py): N aPads, each
a whole stack around its own router, and the shore, routers meshed as over WiFi; the aMussels'
own docking requests are the one stream every aPad's broker claims from. Exit status 0 when
every aPad docked and released its share with no double claim, 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from dataclasses import asdict
from pathlib import Path

from rich.console import Console
from rich.table import Table

from swarmdock.dashboards.recorder import SwarmRecorder
from swarmdock.runtime.connect import connect
from swarmdock.schemas.errors import SwarmdockError
from swarmdock.schemas.vehicle import DOCK_INDICES
from swarmdock.tools.errors import StackError
from swarmdock.tools.fleet import run_fleet_demo
from swarmdock.tools.launcher import Stack, sim_wiring
from swarmdock.tools.mission import AttemptResult


def run_demo(
    *,
    out: Path,
    seed: int,
    speed: float,
    count: int,
    preset: str,
    charge_s: float,
    attempt_timeout_s: float,
    console: Console,
) -> dict[str, object]:
    out.mkdir(parents=True, exist_ok=True)
    stack = Stack(
        sim_wiring(),
        log_dir=out / "logs",
        service_args={
            "sim": [
                "--speed",
                str(speed),
                "--seed",
                str(seed),
                "--set",
                f'scenario_args={{"count": {count}, "preset": "{preset}"}}',
            ]
        },
    )
    results: list[AttemptResult] = []
    undocks: list[AttemptResult] = []
    stop = threading.Event()
    t_wall = time.monotonic()
    with stack:
        console.print(
            f"[bold]swarmdock demo[/]: router {stack.endpoint}, services "
            f"{', '.join(sim_wiring().services)} (logs in {out / 'logs'})"
        )
        missing = stack.wait_alive(90.0)
        if missing:
            raise StackError(f"services not alive after 90 s: {missing}")
        rec_bus = connect(stack.endpoint)
        recorder = SwarmRecorder(rec_bus, stack.keys, out=out / "recording.rrd")

        def record() -> None:
            while not stop.is_set():
                rec_bus.wait(0.1)
                recorder.pump()

        rec_thread = threading.Thread(target=record, name="recorder", daemon=True)
        rec_thread.start()
        mission = stack.mission()
        try:
            ids = [f"amussel{i + 1}" for i in range(count)]
            captured: set[str] = set()
            for dock in DOCK_INDICES[:count]:
                # the camera docks the cap it finds, so ask for one that no dock holds yet
                mid = next(i for i in ids if i not in captured)
                console.print(f"  docking {mid} at dock {dock} ...")
                r = mission.dock(mid, dock, timeout_s=attempt_timeout_s)
                results.append(r)
                if r.outcome == "docked":
                    captured.add(r.captured_amussel_id or mid)
                console.print(
                    f"    {r.outcome} in {r.duration_s:.1f} s (retries {r.retries}) {r.message}"
                )
                if stack.dead():
                    raise StackError(f"service(s) died: {stack.dead()}")
            console.print(f"  charging for {charge_s:.0f} s ...")
            mission.wait_s(charge_s)
            for r in results:
                if r.outcome == "docked":
                    u = mission.undock(r.dock_index)
                    undocks.append(u)
                    console.print(f"  undock dock {r.dock_index}: {u.outcome}")
            socs = {k: round(v.battery_soc, 3) for k, v in mission.mussel_status.items()}
        finally:
            stop.set()
            rec_thread.join(timeout=5)
            recorder.close()
            mission.close()
            rec_bus.close()
    summary: dict[str, object] = {
        "attempts": [asdict(r) for r in results],
        "undocks": [asdict(u) for u in undocks],
        "docked": sum(r.outcome == "docked" for r in results),
        "total": len(results),
        "battery_soc_end": socs,
        "wall_s": round(time.monotonic() - t_wall, 1),
        "sim_speed": speed,
        "seed": seed,
        "recording": str(out / "recording.rrd"),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def entry(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="swarmdock demo",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument(
        "--speed", type=float, default=2.0, help="simulated seconds per wall second (default 2)"
    )
    parser.add_argument(
        "--count", type=int, default=4, choices=[1, 2, 3, 4], help="aMussels to dock (one per dock)"
    )
    parser.add_argument("--preset", choices=["calm", "turbulent"], default="calm")
    parser.add_argument(
        "--charge",
        type=float,
        default=20.0,
        dest="charge_s",
        help="simulated seconds to charge before undocking",
    )
    parser.add_argument(
        "--attempt-timeout", type=float, default=240.0, help="simulated seconds per docking attempt"
    )
    parser.add_argument(
        "--apads",
        type=int,
        default=1,
        choices=range(1, 9),
        metavar="N",
        help="N > 1: a swarm on one water instead: N simulated aPads (each its own stack and "
        "router) and the shore; the aMussels' own requests drive the brokers, and it ends when "
        "every aPad docked and released --per-apad of them",
    )
    parser.add_argument(
        "--per-apad",
        type=int,
        default=2,
        choices=[1, 2, 3, 4],
        help="with --apads: aMussels around each aPad, and how many each must dock (default 2)",
    )
    parser.add_argument(
        "--timeout",
        type=float,
        default=600.0,
        help="with --apads: wall seconds before giving up (default 600)",
    )
    args = parser.parse_args(argv)
    if not (args.speed > 0 and args.attempt_timeout > 0 and args.timeout > 0):  # nan too
        parser.error("--speed, --attempt-timeout and --timeout must be positive")
    if not args.charge_s >= 0:
        parser.error("--charge must be zero or more")
    console = Console()
    if args.apads > 1:
        return _fleet(args, console)
    try:
        s = run_demo(
            out=args.out,
            seed=args.seed,
            speed=args.speed,
            count=args.count,
            preset=args.preset,
            charge_s=args.charge_s,
            attempt_timeout_s=args.attempt_timeout,
            console=console,
        )
    except (SwarmdockError, RuntimeError, OSError) as exc:  # a stack that would not run
        console.print(f"[red]demo failed:[/] {exc}")
        return 1
    t = Table(title=f"docking summary ({s['docked']}/{s['total']} docked)")
    for col in ("aMussel", "captured", "dock", "outcome", "time to dock [s]", "retries", "note"):
        t.add_column(col)
    for a in s["attempts"]:  # type: ignore[attr-defined]
        t.add_row(
            a["amussel_id"],
            a.get("captured_amussel_id") or "-",
            str(a["dock_index"]),
            a["outcome"],
            f"{a['duration_s']:.1f}",
            str(a["retries"]),
            a["message"][:60],
        )
    console.print(t)
    console.print(f"battery at the end: {s['battery_soc_end']}")
    console.print(
        f"recording: {s['recording']}  (open with `.venv/bin/rerun {s['recording']}`); "
        f"summary: {args.out / 'summary.json'}"
    )
    return 0 if s["docked"] == s["total"] else 1


def _fleet(args: argparse.Namespace, console: Console) -> int:
    try:
        s = run_fleet_demo(
            n_apads=args.apads,
            per_apad=args.per_apad,
            out=args.out,
            seed=args.seed,
            speed=args.speed,
            preset=args.preset,
            charge_s=args.charge_s,
            timeout_s=args.timeout,
            console=console,
        )
    except (SwarmdockError, RuntimeError, OSError) as exc:  # a stack that would not run
        console.print(f"[red]demo failed:[/] {exc}")
        return 1
    t = Table(title=f"swarm summary ({'ok' if s['ok'] else 'NOT done'}, {s['wall_s']} s wall)")
    for col in ("aPad", "docked", "released"):
        t.add_column(col)
    docked: dict[str, list[str]] = s["docked"]  # type: ignore[assignment]
    released: dict[str, list[str]] = s["released"]  # type: ignore[assignment]
    for apad in s["apads"]:  # type: ignore[attr-defined]
        t.add_row(apad, ", ".join(docked.get(apad, [])), ", ".join(released.get(apad, [])))
    console.print(t)
    for what in ("double_claims", "double_docked"):
        console.print(f"{what.replace('_', ' ')}: {len(s[what]) or 'none'}")  # type: ignore[arg-type]
    console.print(f"summary: {args.out / 'summary.json'}; service logs: {args.out / 'logs'}")
    return 0 if s["ok"] else 1


if __name__ == "__main__":
    sys.exit(entry(sys.argv[1:]))
