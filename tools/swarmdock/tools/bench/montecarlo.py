"""``swarmdock bench``: the benchmarks. They print their figures; no test asserts a time.

* ``bench docking --trials N --seed S [--json]``: Monte Carlo docking attempts with every
  vehicle service in the loop (separate processes over Zenoh, accelerated sim time), stratified
  over condition (calm / turbulent) and start-distance band; success rate and time to dock per
  band.
* ``bench all [--quick] [--json]``: every speed figure beside its bare-library baseline measured
  in the same run (see :mod:`swarmdock.tools.bench.speed`).
"""

from __future__ import annotations

import argparse
import json
import statistics
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.progress import Progress
from rich.table import Table

BANDS_M = ((1.0, 4.0), (4.0, 5.0), (5.0, 10.0), (10.0, 15.0))
CONDITIONS = ("calm", "turbulent")


@dataclass
class Trial:
    index: int
    seed: int
    condition: str
    distance_m: float
    dock_index: int
    outcome: str
    time_to_dock_s: float
    retries: int
    message: str


def run_trial(
    index: int,
    seed: int,
    condition: str,
    distance_m: float,
    dock_index: int,
    *,
    speed: float,
    timeout_s: float,
    log_dir: Path | None,
) -> Trial:
    from swarmdock.tools.launcher import Stack, sim_wiring

    args = {
        "sim": [
            "--scenario",
            "trial",
            "--seed",
            str(seed),
            "--speed",
            str(speed),
            "--set",
            "scenario_args="
            + json.dumps({"distance_m": distance_m, "condition": condition}, separators=(",", ":")),
        ]
    }
    with Stack(
        sim_wiring(),
        service_args=args,
        log_dir=log_dir / f"trial{index:04d}" if log_dir else None,
    ) as stack:
        missing = stack.wait_alive(90)
        if missing:
            outcome, duration_s, retries, message = "error", 0.0, 0, f"not alive: {missing}"
        else:
            with stack.mission() as mission:
                r = mission.dock("amussel1", dock_index, timeout_s=timeout_s)
            outcome, duration_s, retries, message = r.outcome, r.duration_s, r.retries, r.message
    return Trial(
        index, seed, condition, distance_m, dock_index, outcome, duration_s, retries, message[:120]
    )


def summarise(trials: list[Trial]) -> dict[str, Any]:
    bands = []
    for cond in CONDITIONS:
        for lo, hi in BANDS_M:
            ts = [t for t in trials if t.condition == cond and lo <= t.distance_m <= hi]
            if not ts:
                continue
            ok = [t for t in ts if t.outcome == "docked"]
            bands.append(
                {
                    "condition": cond,
                    "min_distance_m": lo,
                    "max_distance_m": hi,
                    "trials": len(ts),
                    "successes": len(ok),
                    "success_rate": len(ok) / len(ts),
                    "median_time_to_dock_s": statistics.median(t.time_to_dock_s for t in ok)
                    if ok
                    else None,
                    "mean_retries": float(np.mean([t.retries for t in ok])) if ok else None,
                }
            )
    ok = [t for t in trials if t.outcome == "docked"]
    return {
        "trials": len(trials),
        "successes": len(ok),
        "success_rate": len(ok) / len(trials) if trials else 0.0,
        "bands": bands,
        "failures": [asdict(t) for t in trials if t.outcome != "docked"],
    }


def docking_entry(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="swarmdock bench docking",
        description="Monte Carlo docking benchmark: randomised attempts (start distance 1-15 m, "
        "bearing, heading, calm / turbulent water, drift, lighting, seed) with every "
        "vehicle service in the loop over Zenoh, in accelerated sim time.",
    )
    parser.add_argument("--trials", type=int, default=40)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--speed", type=float, default=3.0, help="sim seconds per wall second")
    parser.add_argument("--timeout", type=float, default=200.0, help="sim seconds per attempt")
    parser.add_argument("--conditions", nargs="+", choices=CONDITIONS, default=list(CONDITIONS))
    parser.add_argument(
        "--bands",
        nargs="+",
        type=int,
        choices=range(len(BANDS_M)),
        default=list(range(len(BANDS_M))),
        help="distance bands to draw from: "
        + ", ".join(f"{i}={lo:g}-{hi:g} m" for i, (lo, hi) in enumerate(BANDS_M)),
    )
    parser.add_argument("--logs", type=Path, help="keep every trial's service logs here")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    strata = [(c, BANDS_M[b]) for c in args.conditions for b in args.bands]
    trials: list[Trial] = []
    console = Console(stderr=True)
    with Progress(console=console, transient=args.json) as bar:
        task = bar.add_task("docking trials", total=args.trials)
        for i in range(args.trials):
            cond, (lo, hi) = strata[i % len(strata)]
            dist = float(rng.uniform(lo, hi))
            t = run_trial(
                i,
                int(rng.integers(0, 2**31)),
                cond,
                dist,
                int(rng.integers(0, 4)),
                speed=args.speed,
                timeout_s=args.timeout,
                log_dir=args.logs,
            )
            trials.append(t)
            bar.update(
                task,
                advance=1,
                description=f"docking trials ({sum(x.outcome == 'docked' for x in trials)}/{len(trials)} docked)",
            )
    result = summarise(trials)
    result.update(seed=args.seed, speed=args.speed)
    if args.json:
        print(json.dumps(result))
        return 0
    table = Table(title=f"docking Monte Carlo: {result['successes']}/{result['trials']} docked")
    for col in ("condition", "distance [m]", "trials", "success rate", "median time to dock [s]"):
        table.add_column(col)
    for b in result["bands"]:
        med = b["median_time_to_dock_s"]
        table.add_row(
            b["condition"],
            f"{b['min_distance_m']:g}-{b['max_distance_m']:g}",
            str(b["trials"]),
            f"{b['success_rate']:.1%}",
            f"{med:.1f}" if med else "-",
        )
    Console().print(table)
    for f in result["failures"]:
        Console().print(
            f"  failed: {f['condition']} {f['distance_m']:.1f} m seed {f['seed']}: "
            f"{f['outcome']} {f['message']}"
        )
    return 0
