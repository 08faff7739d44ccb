"""``swarmdock scenario {lake,lagoon}``: the paper's two field experiments in the simulator, with
every vehicle service in the loop, and plots like the paper's Figures 19, 20 and 24.

* ``lake``: the structured experiment: an anchored aMussel, the aPad started at 4.18 / 5.11 /
  4.13 / 4.16 m and turned away from it, five attempts (Fig. 19: trajectories; Fig. 20: the
  filtered image offsets over time).
* ``lagoon``: the stress test: wind and chop, a drifting aMussel, turbulent parameters chosen
  automatically, six dock / undock cycles in a row (Fig. 24: offsets and distance over time).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from rich.console import Console

from swarmdock.runtime.bus import Bus
from swarmdock.schemas import messages as m
from swarmdock.schemas.errors import SwarmdockError
from swarmdock.tools.errors import StackError
from swarmdock.tools.launcher import Stack, sim_wiring
from swarmdock.tools.mission import AttemptResult, MissionClient


@dataclass
class Trace:
    """What the plots need, recorded from the bus during a run."""

    t_s: list[float] = field(default_factory=list)
    apad_ne: list[tuple[float, float]] = field(default_factory=list)
    mussel_ne: list[tuple[float, float]] = field(default_factory=list)
    track_t_s: list[float] = field(default_factory=list)
    ex: list[float] = field(default_factory=list)
    ey: list[float] = field(default_factory=list)
    phases: list[tuple[float, str]] = field(default_factory=list)


class TraceRecorder:
    def __init__(self, bus: Bus, stack: Stack) -> None:
        self.trace = Trace()
        self.world = bus.subscribe(m.SimWorldState, stack.keys.sim_world(), latest_only=True)
        self.track = bus.subscribe(m.Track, stack.keys.track(), latest_only=False)
        self.state = bus.subscribe(m.DockingState, stack.keys.docking_state(), latest_only=True)
        self.bus = bus
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        tr = self.trace
        while not self._stop.wait(0.05):
            w = self.world.latest()
            if w is not None:
                s = w.message
                tr.t_s.append(s.sim_time_ns * 1e-9)
                tr.apad_ne.append((s.apad.north_m, s.apad.east_m))
                mus = s.amussels[0].pose
                tr.mussel_ne.append((mus.north_m, mus.east_m))
            for t in self.track.take():
                if t.message.valid:
                    tr.track_t_s.append(t.message.capture_ns * 1e-9)
                    tr.ex.append(t.message.ex_norm)
                    tr.ey.append(t.message.ey_norm)
            st = self.state.latest()
            if st is not None and (not tr.phases or tr.phases[-1][1] != st.message.phase.value):
                tr.phases.append((st.message.publish_ns * 1e-9, st.message.phase.value))

    def close(self) -> Trace:
        self._stop.set()
        self._thread.join(timeout=2)
        return self.trace


@contextmanager
def _recorded_stack(
    log_dir: Path, sim_args: dict[str, list[str]]
) -> Iterator[tuple[MissionClient, list[Trace]]]:
    """A vehicle stack, a mission client on it and a trace recorder; the trace lands in the
    yielded list when the block ends (also when it fails)."""
    with Stack(sim_wiring(), log_dir=log_dir, service_args=sim_args) as stack:
        if stack.wait_alive(90):
            raise StackError("stack did not start")
        mission = stack.mission()
        rec = TraceRecorder(mission.bus, stack)
        traces: list[Trace] = []
        try:
            yield mission, traces
        finally:
            traces.append(rec.close())
            mission.close()


def _sim_args(
    scenario: str, seed: int, speed: float, extra: dict[str, Any]
) -> dict[str, list[str]]:
    return {
        "sim": [
            "--scenario",
            scenario,
            "--seed",
            str(seed),
            "--speed",
            str(speed),
            "--set",
            "scenario_args=" + json.dumps(extra, separators=(",", ":")),
        ]
    }


def run_lake(out: Path, *, seed: int, speed: float, console: Console) -> dict[str, Any]:
    from swarmdock.sim.scenarios import LAKE_START_DISTANCES_M

    traces, results = [], []
    # as in the paper's final run: the first start point twice, then clockwise round the circle
    for attempt, start in enumerate((0, 0, 1, 2, 3)):
        with _recorded_stack(
            out / "logs" / f"attempt{attempt + 1}",
            _sim_args("lake", seed + attempt, speed, {"start_index": start}),
        ) as (mission, trace):
            r = mission.dock("amussel1", 0, timeout_s=240)
            lost = sum(1 for e in mission.log if e.kind == m.DockingEventKind.TARGET_LOST)
        traces += trace
        results.append(
            {**asdict(r), "start_distance_m": LAKE_START_DISTANCES_M[start], "lost_sight": lost}
        )
        console.print(
            f"  attempt {attempt + 1}: from {LAKE_START_DISTANCES_M[start]} m: {r.outcome} "
            f"in {r.duration_s:.1f} s, lost sight {lost}x"
        )
    _plot_lake(out, traces, results)
    return {"attempts": results, "docked": sum(r["outcome"] == "docked" for r in results)}


def run_lagoon(
    out: Path, *, seed: int, speed: float, cycles: int, console: Console
) -> dict[str, Any]:
    results: list[dict[str, Any]] = []
    with _recorded_stack(out / "logs", _sim_args("lagoon", seed, speed, {})) as (mission, traces):
        for c in range(cycles):
            r: AttemptResult = mission.dock("amussel1", 0, timeout_s=300)
            u = mission.undock(0) if r.outcome == "docked" else None
            condition = mission.last_state.condition.value if mission.last_state else "?"
            results.append(
                {**asdict(r), "undock": u.outcome if u else None, "condition": condition}
            )
            console.print(
                f"  cycle {c + 1}: {r.outcome} in {r.duration_s:.1f} s "
                f"(retries {r.retries}, {condition}), undock {u.outcome if u else '-'}"
            )
            if r.outcome != "docked":
                break
    _plot_lagoon(out, traces[0])
    ok = [r for r in results if r["outcome"] == "docked" and r["undock"] == "undocked"]
    return {"cycles": results, "successful_cycles_in_a_row": len(ok)}


def _plot_lake(out: Path, traces: list[Trace], results: list[dict[str, Any]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 6))
    for i, tr in enumerate(traces):
        if not tr.apad_ne:
            continue
        n, e = zip(*tr.apad_ne, strict=True)
        ax.plot(
            e,
            n,
            label=f"attempt {i + 1} ({results[i]['start_distance_m']} m): {results[i]['outcome']}",
        )
        ax.plot(e[0], n[0], "o", color=ax.lines[-1].get_color())
    ax.plot(0, 0, "r*", markersize=14, label="aMussel (anchored)")
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_aspect("equal")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title("Lake experiment: aPad trajectories (cf. paper Fig. 19)")
    fig.savefig(out / "lake_trajectories.png", dpi=120, bbox_inches="tight")
    plt.close(fig)
    tr = traces[0]
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    t0 = tr.t_s[0] if tr.t_s else 0.0
    a1.plot([t - t0 for t in tr.track_t_s], tr.ex, ".", ms=2)
    a1.set_ylabel("filtered ex")
    a2.plot([t - t0 for t in tr.track_t_s], tr.ey, ".", ms=2)
    a2.axhline(-0.5, color="r", lw=0.8, ls="--", label="height threshold")
    a2.set_ylabel("filtered ey")
    a2.set_xlabel("time [s]")
    for a in (a1, a2):
        for t, _ph in tr.phases:
            a.axvline(t - t0, color="grey", lw=0.5)
        a.set_ylim(-1, 1)
        a.grid(True, alpha=0.3)
    a2.legend(fontsize=7)
    a1.set_title("Lake attempt 1: aMussel position in the image (cf. paper Fig. 20)")
    fig.savefig(out / "lake_offsets.png", dpi=120, bbox_inches="tight")
    plt.close(fig)


def _plot_lagoon(out: Path, tr: Trace) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2, a3) = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    t0 = tr.t_s[0] if tr.t_s else 0.0
    a1.plot([t - t0 for t in tr.track_t_s], tr.ex, ".", ms=2)
    a1.set_ylabel("filtered ex")
    a2.plot([t - t0 for t in tr.track_t_s], tr.ey, ".", ms=2)
    a2.axhline(-0.5, color="r", lw=0.8, ls="--")
    a2.set_ylabel("filtered ey")
    dist = [
        math.hypot(a[0] - b[0], a[1] - b[1]) for a, b in zip(tr.apad_ne, tr.mussel_ne, strict=True)
    ]
    a3.plot([t - t0 for t in tr.t_s], dist)
    a3.set_ylabel("aPad-aMussel [m]")
    a3.set_xlabel("time [s]")
    for t, ph in tr.phases:
        if ph in ("grasp", "undock"):
            for a in (a1, a2, a3):
                a.axvline(t - t0, color="g" if ph == "grasp" else "orange", lw=0.6)
    for a in (a1, a2, a3):
        a.grid(True, alpha=0.3)
    a1.set_title(
        "Lagoon: six dock / undock cycles in chop (cf. paper Fig. 24); green: grasp, orange: undock"
    )
    fig.savefig(out / "lagoon_cycles.png", dpi=120, bbox_inches="tight")
    plt.close(fig)


def entry(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="swarmdock scenario",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("name", choices=["lake", "lagoon"])
    parser.add_argument("--out", type=Path, help="output folder (default out/scenarios/NAME)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--speed", type=float, default=3.0, help="sim seconds per wall second")
    parser.add_argument("--cycles", type=int, default=6, help="lagoon: dock/undock cycles")
    args = parser.parse_args(argv)
    if not args.speed > 0:  # nan too
        parser.error("--speed must be positive")
    if args.cycles < 1:
        parser.error("--cycles must be at least 1")
    out = args.out or Path("out/scenarios") / args.name
    out.mkdir(parents=True, exist_ok=True)
    console = Console()
    console.print(f"[bold]scenario {args.name}[/] -> {out}")
    try:
        if args.name == "lake":
            summary = run_lake(out, seed=args.seed, speed=args.speed, console=console)
        else:
            summary = run_lagoon(
                out, seed=args.seed, speed=args.speed, cycles=args.cycles, console=console
            )
    except SwarmdockError as exc:
        console.print(f"[red]scenario failed:[/] {exc}")
        return 1
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    console.print(f"summary and plots in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(entry(sys.argv[1:]))
