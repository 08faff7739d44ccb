"""``swarmdock bench``: the benchmarks. They print their figures; no test asserts a time.

* ``bench docking --trials N --seed S [--decoy] [--json]``: Monte Carlo docking attempts with every
  vehicle service in the loop (separate processes over Zenoh), stratified over condition (calm /
  turbulent) and start-distance band; success rate with its Wilson interval and time to dock per
  band. By default in lockstep (:mod:`swarmdock.runtime.lockstep`): the world waits for every
  service at each step, so one seed gives one JSON and a trial runs as fast as the machine
  allows; ``--paced`` runs the world at ``--speed`` x real time instead (the latency path).
* ``bench all [--quick] [--json]``: every speed figure beside its bare-library baseline measured
  in the same run (see :mod:`swarmdock.tools.bench.speed`).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import sys
import tempfile
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from rich.console import Console
from rich.progress import Progress
from rich.table import Table

from swarmdock.services.camera.config import CameraSettings
from swarmdock.tools.argcheck import make_dir
from swarmdock.tools.errors import StackError
from swarmdock.tools.stats import wilson

if TYPE_CHECKING:
    from swarmdock.tools.prefork import Preforker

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
    #: lockstep steps at which the world went on without a service (0: reproducible)
    lockstep_stalls: int = 0


#: the services of a docking trial: the vehicle's loop (the broker plays no part in one attempt)
TRIAL_SERVICES = ("sim", "camera", "motion", "charger", "hue", "nn", "fusion", "align", "docking")
#: the aMussel a trial docks (``--decoy`` adds ``amussel2``, never asked for)
ASKED = "amussel1"
#: the simulated seconds one lockstep step request asks for: the world runs on to the end of
#: the chunk in which the trial ends (half a chunk a trial on average, for nothing)
STEP_CHUNK_S = 0.25
#: the camera's frame rate in a trial: its default (the trial's wiring sets none)
TRIAL_FRAME_RATE_HZ = float(CameraSettings.model_fields["frame_rate_hz"].default)
#: a lockstep trial's environment: every service reports its steps; hash order fixed as well;
#: OpenCV on one thread (trials run side by side, one a core: its pool of a thread a core only
#: woke, yielded and switched, ~2 % of a trial's CPU; the frames are the same)
LOCKSTEP_ENV = {
    "SWARMDOCK_SIM_LOCKSTEP": "true",
    "PYTHONHASHSEED": "0",
    "OPENCV_FOR_THREADS_NUM": "1",
}


#: the lines of each service log a trial whose stack broke prints (without ``--logs``)
TAIL_LINES = 30


@contextlib.contextmanager
def _trial_logs(log_dir: Path | None, index: int) -> Iterator[tuple[Path, bool]]:
    """Where a trial's services log, and whether it is kept: ``log_dir/trialNNNN``, or without
    ``log_dir`` a temporary directory: hundreds of trials stay quiet (the band's 20 000 lines),
    and a trial whose stack breaks prints the last :data:`TAIL_LINES` of each log (a lockstep
    trial gives the same run again with ``--logs``)."""
    if log_dir is not None:
        yield log_dir / f"trial{index:04d}", True
        return
    with tempfile.TemporaryDirectory(prefix=f"swarmdock-trial{index:04d}-") as tmp:
        try:
            yield Path(tmp), False
        except StackError:
            for path in sorted(Path(tmp).glob("*.log")):
                lines = path.read_text(errors="replace").splitlines()[-TAIL_LINES:]
                print(
                    f"--- trial {index}: the last {len(lines)} lines of {path.name}",
                    file=sys.stderr,
                )
                print("\n".join(lines), file=sys.stderr)
            raise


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
    lockstep: bool = True,
    composed: bool = False,
    decoy: bool = False,
    prefork: Preforker | None = None,
) -> Trial:
    from swarmdock.runtime.errors import BusError, ClockError
    from swarmdock.tools import wiring as wiring_mod
    from swarmdock.tools.launcher import Stack, json_assignment, sim_wiring
    from swarmdock.tools.mission import MissionError

    scenario: dict[str, Any] = {"distance_m": distance_m, "condition": condition}
    if decoy:
        scenario["decoy"] = True
    sim_args = [
        "--scenario",
        "trial",
        "--seed",
        str(seed),
        "--speed",
        str(speed),
        "--set",
        "scenario_args=" + json.dumps(scenario, separators=(",", ":")),
    ]
    env = None
    service_args = {"sim": sim_args}
    if lockstep:
        # no service yields its core in lockstep: niceness orders work when the cores are short
        # in real time (the wiring's nn and align); here it only slows each step (~8 %)
        service_args.update({s: ["--set", "nice=0"] for s in TRIAL_SERVICES if s != "sim"})
        sim_args += [
            "--stepped",
            "--set",
            json_assignment("lockstep_services", [s for s in TRIAL_SERVICES if s != "sim"]),
            # the camera twin is a trial's only reader of the world state, and in lockstep it
            # renders at its own frame times, where a state at its rate is put in the same
            # step: the 30 Hz default's other two thirds were encoded, put and never read
            # (the same JSON, ~3 % less CPU)
            "--set",
            f"world_rate_hz={TRIAL_FRAME_RATE_HZ:g}",
        ]
        env = LOCKSTEP_ENV
    stalls = 0
    with (
        _trial_logs(log_dir, index) as (trial_dir, kept),
        Stack(
            # in lockstep the simulator joins the vehicle's process and session too: every step's
            # tick and reports then stay inside one session (the same results, ~20 % less time)
            wiring_mod.composed(sim_wiring(), apart={"sim": "vehicle"} if lockstep else None)
            if composed
            else sim_wiring(),
            services=TRIAL_SERVICES,
            service_args=service_args,
            env=env,
            log_dir=trial_dir,
            prefork=prefork,
            logs_kept=kept,
        ) as stack,
    ):
        missing = stack.wait_alive(90)
        if missing:
            outcome, duration_s, retries, message = "error", 0.0, 0, f"not alive: {missing}"
        else:
            try:
                r, stalls = _dock(stack, lockstep, dock_index, timeout_s)
            # a service died under the trial: say which, and stop (in lockstep the simulator
            # shares its process, so the world's clock may be gone with it, and a step asked
            # of it finds no one to answer: BusError, before the launcher has seen it exit)
            except (MissionError, ClockError, BusError) as exc:
                dead = stack.dead()
                deadline = time.monotonic() + 3.0
                while not dead and time.monotonic() < deadline:  # its session went first
                    time.sleep(0.05)
                    dead = stack.dead()
                raise StackError(
                    str(exc)
                    + (f"; exited: {dead}" if dead else "")
                    + (f" (logs in {trial_dir})" if kept else " (its log lines above)")
                ) from None
            outcome, duration_s, retries, message = r.outcome, r.duration_s, r.retries, r.message
            if outcome == "docked" and r.captured_amussel_id not in (None, ASKED):
                # docked, but not the aMussel asked for (the decoy): not a success
                outcome, message = "wrong_amussel", f"captured {r.captured_amussel_id}: {message}"
    return Trial(
        index,
        seed,
        condition,
        distance_m,
        dock_index,
        outcome,
        round(duration_s, 6),
        retries,
        message[:120],
        stalls,
    )


def _dock(stack: Any, lockstep: bool, dock_index: int, timeout_s: float) -> tuple[Any, int]:
    """One trial's docking on a stack that came alive: the result and the lockstep stalls."""
    from swarmdock.runtime.clock import ManualClock
    from swarmdock.schemas import messages as m

    stalls = 0
    # in lockstep the world moves only on this process's step requests: their replies set the
    # mission's clock (the swarm clock's ticks need not reach it), on the router's session
    stepped = ManualClock()
    with stack.mission(clock=stepped if lockstep else None, on_router=lockstep) as mission:
        if lockstep:
            bus, keys = mission.bus, mission.keys

            def step(duration_s: float) -> None:
                ask = m.SimStepRequest(
                    sender_id="bench", capture_ns=0, publish_ns=0, duration_s=duration_s
                )
                tick = bus.request(keys.sim_step(), m.ClockTick, ask, timeout_s=600)
                stepped.set_ns(tick.sim_time_ns)

            mission.wait_ready()
            r = mission.dock_stepped(
                ASKED, dock_index, step, timeout_s=timeout_s, chunk_s=STEP_CHUNK_S
            )
            status = bus.request(keys.service_status("sim"), m.ServiceStatus)
            stalls = int(status.detail.get("lockstep_stalls", 0))
        else:
            r = mission.dock(ASKED, dock_index, timeout_s=timeout_s)
    return r, stalls


def summarise(trials: list[Trial]) -> dict[str, Any]:
    bands = []
    for cond in CONDITIONS:
        for lo, hi in BANDS_M:
            ts = [t for t in trials if t.condition == cond and lo <= t.distance_m <= hi]
            if not ts:
                continue
            ok = [t for t in ts if t.outcome == "docked"]
            low, high = wilson(len(ok), len(ts))
            bands.append(
                {
                    "condition": cond,
                    "min_distance_m": lo,
                    "max_distance_m": hi,
                    "trials": len(ts),
                    "successes": len(ok),
                    "success_rate": len(ok) / len(ts),
                    "success_rate_95ci": [round(low, 4), round(high, 4)],
                    "median_time_to_dock_s": round(
                        statistics.median(t.time_to_dock_s for t in ok), 3
                    )
                    if ok
                    else None,
                    "mean_retries": round(float(np.mean([t.retries for t in ok])), 3)
                    if ok
                    else None,
                }
            )
    ok = [t for t in trials if t.outcome == "docked"]
    low, high = wilson(len(ok), len(trials)) if trials else (0.0, 1.0)
    return {
        "trials": len(trials),
        "successes": len(ok),
        "success_rate": len(ok) / len(trials) if trials else 0.0,
        "success_rate_95ci": [round(low, 4), round(high, 4)],
        "lockstep_stalls": sum(t.lockstep_stalls for t in trials),
        "bands": bands,
        "failures": [asdict(t) for t in trials if t.outcome != "docked"],
        "attempts": [asdict(t) for t in trials],
    }


#: how often a run whose stderr is no terminal says how far it is (wall seconds)
PLAIN_PROGRESS_S = 30.0


def _min_s(seconds: float) -> str:
    return f"{int(seconds // 60)} min {int(seconds % 60)} s"


def docking_entry(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="swarmdock bench docking",
        description="Monte Carlo docking benchmark: randomised attempts (start distance 1-15 m, "
        "bearing, heading, calm / turbulent water, drift, lighting, seed) with every "
        "vehicle service in the loop over Zenoh. In lockstep by default: the world waits for "
        "every service at each step, so the same --seed prints the same JSON, as fast as the "
        "machine allows. Success rates come with 95 % Wilson intervals. Exit 0 with the "
        "figures (failed trials among them), 1 when a trial's stack broke twice (a service "
        "died: named, and no figures; a stack that breaks once is said and its trial run "
        "again on a fresh one), 2 on a bad argument.",
    )
    parser.add_argument("--trials", type=int, default=40)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--paced",
        action="store_true",
        help="run the world at --speed x real time instead of in lockstep (not reproducible)",
    )
    parser.add_argument(
        "--speed", type=float, default=3.0, help="with --paced: sim seconds per wall second"
    )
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
    parser.add_argument(
        "--jobs",
        type=int,
        help="trials run at once, each its own stack and router. Lockstep results do not "
        "depend on it, and a lockstep trial waits on its own messages about half the time, so "
        "the default there is twice the cores (24 trials on 2 cores: 126 s with 3 jobs, "
        "109-118 s with 4, 107-145 s with 6 or 8: more at once costs each trial more CPU); "
        "paced results do, and the default there is 1",
    )
    layout = parser.add_mutually_exclusive_group()
    layout.add_argument(
        "--composed",
        dest="layout",
        action="store_const",
        const="composed",
        help="every vehicle service of a trial in one process on one Zenoh session "
        "(composition; in lockstep the simulator with them): the default in lockstep, where "
        "the results do not depend on it and it saves the CPU of nine more interpreters and "
        "the router's hops",
    )
    layout.add_argument(
        "--processes",
        dest="layout",
        action="store_const",
        const="processes",
        help="every vehicle service its own process, as `swarmdock up` runs them: the default "
        "with --paced, where the layout changes the latencies and so the results",
    )
    parser.add_argument(
        "--decoy",
        action="store_true",
        help="a second aMussel in every trial (1.5-5 m away, at least 60 deg from the one "
        "asked for): a docking counts only when the dock holds the one asked for "
        "(outcome wrong_amussel otherwise)",
    )
    parser.add_argument(
        "--no-prefork",
        dest="prefork",
        action="store_false",
        help="start every trial's processes as fresh interpreters: by default in lockstep they "
        "fork from one that has imported the services once (~1.4 CPU s saved a trial, the "
        "same results)",
    )
    parser.add_argument(
        "--logs",
        type=Path,
        help="keep every trial's service logs here (DIR/trialNNNN/); without it they live only "
        "as long as their trial, and a trial whose stack breaks prints their last lines",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    if args.jobs is None:
        args.jobs = 1 if args.paced else 2 * (os.cpu_count() or 1)
    if args.jobs < 1:
        parser.error("--jobs must be at least 1")
    if args.trials < 1:
        parser.error("--trials must be at least 1")
    if not (args.speed > 0 and args.timeout > 0):  # also refuses nan
        parser.error("--speed and --timeout must be positive")
    if args.logs is not None:
        make_dir(parser, args.logs, "--logs")
    composed = (args.layout or ("processes" if args.paced else "composed")) == "composed"
    rng = np.random.default_rng(args.seed)
    strata = [(c, BANDS_M[b]) for c in args.conditions for b in args.bands]
    plans = []  # every trial drawn up front, in order: the same trials whatever --jobs
    for i in range(args.trials):
        cond, (lo, hi) = strata[i % len(strata)]
        dist = float(rng.uniform(lo, hi))
        plans.append((i, int(rng.integers(0, 2**31)), cond, dist, int(rng.integers(0, 4))))
    trials: list[Trial] = []
    console = Console(stderr=True)

    #: trials whose stack broke once and that ran again on a fresh stack (see ``one``)
    restarted: list[str] = []

    def one(plan: tuple[int, int, str, float, int]) -> Trial:
        def attempt() -> Trial:
            return run_trial(
                *plan,
                speed=args.speed,
                timeout_s=args.timeout,
                log_dir=args.logs,
                lockstep=not args.paced,
                composed=composed,
                decoy=args.decoy,
                prefork=prefork,
            )

        # a trial whose stack breaks runs once more on a fresh one before the run stops: a
        # fault of the machine (a port, a process) passes and keeps the other trials' hours,
        # a broken service breaks it again. In lockstep the second run gives what the first
        # would have (the trial's seed decides it); it is said, and named in the JSON
        trial = f"trial {plan[0]} (seed {plan[1]})"
        try:
            return attempt()
        except StackError as exc:
            why = f"{trial}: {exc}"
            # one plain line, as the last one is (a rich console wraps it at its width)
            print(f"bench docking: {why}; running it again on a fresh stack", file=sys.stderr)
            restarted.append(why)
        try:
            return attempt()
        except StackError as exc:
            raise StackError(f"{trial}: {exc}") from None

    from swarmdock.tools.launcher import stack_env
    from swarmdock.tools.prefork import Preforker, service_modules

    # in lockstep every trial's processes fork from one interpreter that has imported the
    # services (~1.5 CPU s a process saved; the same JSON); paced trials start as `up` does
    prefork = (
        None
        if args.paced or not args.prefork
        else Preforker(stack_env(LOCKSTEP_ENV), preload=service_modules(TRIAL_SERVICES))
    )
    # on a log file or a pipe rich draws no bar: a plain line now and then, and at the end
    plain = not console.is_terminal
    with (
        prefork or contextlib.nullcontext(),
        # a trial takes seconds: the bar is drawn twice a second, not rich's ten times (and
        # not at all where it is not shown: its thread redrew it for nothing, ~10 % of this
        # process's CPU in a long run)
        Progress(console=console, transient=args.json, refresh_per_second=2, disable=plain) as bar,
        ThreadPoolExecutor(max_workers=args.jobs) as pool,
    ):
        task = bar.add_task("docking trials", total=args.trials)
        started = time.monotonic()
        said = started
        try:
            for t in (f.result() for f in as_completed([pool.submit(one, p) for p in plans])):
                trials.append(t)
                docked = sum(x.outcome == "docked" for x in trials)
                bar.update(
                    task, advance=1, description=f"docking trials ({docked}/{len(trials)} docked)"
                )
                now = time.monotonic()
                if plain and (now - said >= PLAIN_PROGRESS_S or len(trials) == args.trials):
                    said = now
                    done, left_s = len(trials), (now - started) / len(trials)
                    left_s *= args.trials - done
                    print(
                        f"bench docking: {done}/{args.trials} trials done ({docked} docked) in "
                        f"{_min_s(now - started)}"
                        + (f", ~{_min_s(left_s)} left" if done < args.trials else ""),
                        file=sys.stderr,
                        flush=True,
                    )
        except StackError as exc:  # the stack broke under a trial: the others would too
            pool.shutdown(wait=True, cancel_futures=True)
            print(f"bench docking: {exc}", file=sys.stderr)
            return 1
    trials.sort(key=lambda t: t.index)
    result = summarise(trials)
    result.update(seed=args.seed, mode="paced" if args.paced else "lockstep")
    if restarted:  # (absent when none: a clean run's JSON is what it always was)
        result["stacks_restarted"] = sorted(restarted)
    if args.decoy:
        result["decoy"] = True
    if args.paced and composed:  # in lockstep the JSON is the same either way
        result["composed"] = True
    if args.paced:
        result["speed"] = args.speed
    if args.json:
        print(json.dumps(result))
        return 0
    table = Table(title=f"docking Monte Carlo: {result['successes']}/{result['trials']} docked")
    for col in (
        "condition",
        "distance [m]",
        "trials",
        "success rate",
        "95% interval",
        "median time to dock [s]",
    ):
        table.add_column(col)
    for b in result["bands"]:
        med = b["median_time_to_dock_s"]
        low, high = b["success_rate_95ci"]
        table.add_row(
            b["condition"],
            f"{b['min_distance_m']:g}-{b['max_distance_m']:g}",
            str(b["trials"]),
            f"{b['success_rate']:.1%}",
            f"{low:.1%}-{high:.1%}",
            f"{med:.1f}" if med else "-",
        )
    Console().print(table)
    if result["lockstep_stalls"]:
        Console().print(
            f"  lockstep: the world went on without a service {result['lockstep_stalls']} "
            "time(s): those trials are not reproducible (see --logs)"
        )
    for f in result["failures"]:
        Console().print(
            f"  failed: {f['condition']} {f['distance_m']:.1f} m seed {f['seed']}: "
            f"{f['outcome']} {f['message']}"
        )
    return 0
