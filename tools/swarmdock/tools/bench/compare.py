"""``swarmdock bench compare REV``: this tree's speed against another revision's, in alternating
pairs, so that a change of a few per cent shows on a machine whose speed wanders.

On this project's 2-core VM one ``bench all`` can run twice as slow as the one before it (stop
61's: bare physics at 117x real time, against ~250x in a quiet window), so whole runs on
different days compare only by their ratios to their baselines. Here each pair times REV's code
and this tree's one right after the other, on the same frames, the order swapped from pair to
pair, and the figure is the median over the pairs of this tree's value over REV's.

REV's files come from ``git archive`` into a temporary folder (nothing in the checkout changes);
this tree is the working tree as it is, uncommitted changes included. Each side runs in a
Python process of its own with that tree's portions first on ``PYTHONPATH``, in the installed
environment (both sides use the same third-party libraries); the kernel is timed by
``compare_child.py``, this tree's, which calls only what every revision since stop 45 has (an
older one fails with its own error, exit 1). Lower is better for every kernel:

  hue      the hue detection of a twin frame, its horizon given as the camera sends it (us)
  horizon  the horizon estimate of a twin frame (us)
  nn       the network's detection of a twin frame with its verifier, horizon given (us)
  fusion   one fusion cycle, ``bench all``'s ``fusion_cycle_us`` (us)
  onboard  frame -> command p50 on board, a 15 s run of ``bench all``'s on-board layout (ms)

Each kernel's result: every pair's two values, their ratios, the median ratio with a bootstrap
95 % interval over the pairs (``scipy.stats.bootstrap``), how many pairs this tree was faster
in, and the two-sided sign test's p (``scipy.stats.binomtest``). Exit 0 when it ran, 2 for a bad
argument or a revision this repository does not have, 1 when a side failed (its last line).
"""

from __future__ import annotations

import argparse
import io
import json
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from swarmdock.tools.errors import ToolError

KERNELS = ("hue", "horizon", "nn", "fusion", "onboard")
#: the workspace's portions, each an import root (scripts/bootstrap's list)
PORTIONS = ("schemas", "runtime", "sim", "edge", "services", "swarm", "dashboards", "tools")
CHILD = Path(__file__).resolve().with_name("compare_child.py")


class SideFailed(ToolError):
    """One side's kernel did not run."""


def repo_root() -> Path:
    """This checkout's top folder (the tree compared against REV)."""
    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(
            ["git", "rev-parse", "--show-toplevel"],
            cwd=here,
            capture_output=True,
            text=True,
            check=True,
        )
    except (OSError, subprocess.CalledProcessError):
        raise ToolError(f"{here} is not in a git checkout: nothing to compare against") from None
    return Path(out.stdout.strip())


def resolve(root: Path, rev: str) -> str:
    """REV's commit, or ToolError naming it."""
    out = subprocess.run(
        ["git", "rev-parse", "--verify", "--quiet", f"{rev}^{{commit}}"],
        cwd=root,
        capture_output=True,
        text=True,
    )
    if out.returncode != 0 or not out.stdout.strip():
        raise ToolError(f"{rev!r} is not a revision of the repository at {root}")
    return out.stdout.strip()


def export(root: Path, commit: str, dest: Path) -> Path:
    """REV's tracked files under ``dest`` (``git archive``; the checkout is left alone)."""
    tar = subprocess.run(["git", "archive", "--format=tar", commit], cwd=root, capture_output=True)
    if tar.returncode != 0:
        raise ToolError(f"git archive {commit[:12]}: {tar.stderr.decode().strip()}")
    with tarfile.open(fileobj=io.BytesIO(tar.stdout)) as archive:
        archive.extractall(dest, filter="data")
    return dest


def side_env(tree: Path) -> dict[str, str]:
    """The environment that imports ``tree``'s code first."""
    env = dict(os.environ)
    paths = [str(tree / p) for p in PORTIONS if (tree / p).is_dir()]
    if env.get("PYTHONPATH"):
        paths.append(env["PYTHONPATH"])
    env["PYTHONPATH"] = os.pathsep.join(paths)
    return env


def time_side(tree: Path, kernel: str, frames: Path, repeats: int) -> dict[str, Any]:
    """One side's figure for ``kernel`` ({"value", "unit"}), or SideFailed with its last line."""
    out = subprocess.run(
        [sys.executable, str(CHILD), kernel, str(frames), str(repeats)],
        env=side_env(tree),
        capture_output=True,
        text=True,
    )
    lines = out.stdout.strip().splitlines()
    try:
        got = json.loads(lines[-1]) if out.returncode == 0 and lines else None
        value, unit = float(got["value"]), str(got["unit"])  # type: ignore[index]
        source = str(got.get("source", ""))  # type: ignore[union-attr]
    except (TypeError, KeyError, ValueError, AttributeError):
        err = (out.stderr.strip().splitlines() or ["no output"])[-1]
        raise SideFailed(f"{tree}: kernel {kernel} failed (exit {out.returncode}): {err}") from None
    return {"value": value, "unit": unit, "source": source}


def summary(base: list[float], this: list[float]) -> dict[str, Any]:
    """Per pair this / base, their median with a bootstrap interval, wins and the sign test."""
    from scipy import stats

    ratios = [t / b for b, t in zip(base, this, strict=True)]
    wins = sum(r < 1.0 for r in ratios)
    losses = sum(r > 1.0 for r in ratios)
    out: dict[str, Any] = {
        "ratios": ratios,
        "median_ratio": statistics.median(ratios),
        "faster_pairs": wins,
        "slower_pairs": losses,
        "sign_test_p": float(stats.binomtest(wins, wins + losses).pvalue) if wins + losses else 1.0,
        "interval_95": None,
    }
    if len(ratios) >= 3 and len(set(ratios)) > 1:
        ci = stats.bootstrap(
            (np.asarray(ratios),),
            np.median,
            confidence_level=0.95,
            n_resamples=2000,
            method="percentile",
            rng=np.random.default_rng(0),
        ).confidence_interval
        out["interval_95"] = [float(ci.low), float(ci.high)]
    return out


def run(
    rev: str,
    kernels: list[str],
    *,
    pairs: int,
    frames: int,
    repeats: int,
    seed: int = 7,
    progress: bool = True,
) -> dict[str, Any]:
    from swarmdock.tools.bench.speed import _frames, console

    root = repo_root()
    commit = resolve(root, rev)
    result: dict[str, Any] = {"rev": rev, "commit": commit, "pairs": pairs, "kernels": {}}
    with tempfile.TemporaryDirectory(prefix="swarmdock-compare-") as tmp:
        base_tree = export(root, commit, Path(tmp) / "base")
        frames_path = Path(tmp) / "frames.npz"
        np.savez(frames_path, frames=np.stack(_frames(frames, seed)))
        for kernel in kernels:
            its_repeats = 1 if kernel == "onboard" else repeats
            base: list[float] = []
            this: list[float] = []
            unit = ""
            sources: dict[str, str] = {}
            for i in range(pairs):
                # the order swapped from pair to pair: a drift of the machine's speed weighs on
                # both sides alike
                order = [("base", base_tree, base), ("this", root, this)]
                for side, tree, into in order if i % 2 == 0 else order[::-1]:
                    got = time_side(tree, kernel, frames_path, its_repeats)
                    into.append(got["value"])
                    unit = got["unit"]
                    sources.setdefault(side, got["source"])
                if progress:
                    console.print(
                        f"  {kernel} pair {i + 1}/{pairs}: {rev} {base[-1]:.4g}, "
                        f"this tree {this[-1]:.4g} {unit}"
                    )
            result["kernels"][kernel] = {
                "unit": unit,
                #: the timed module's file on each side (the base's in a folder now gone)
                "source": sources,
                "base": base,
                "this": this,
                **summary(base, this),
            }
    return result


def _table(result: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(
        title=f"this tree against {result['rev']} ({result['commit'][:12]}), "
        f"{result['pairs']} alternating pairs; lower is better"
    )
    for col in (
        "kernel",
        "unit",
        result["rev"],
        "this tree",
        "this / rev (95 %)",
        "faster in",
        "p",
    ):
        table.add_column(col, justify="right" if col not in ("kernel", "unit") else "left")
    for name, k in result["kernels"].items():
        ci = k["interval_95"]
        ratio = f"{k['median_ratio']:.3f}" + (f" ({ci[0]:.3f}-{ci[1]:.3f})" if ci else "")
        table.add_row(
            name,
            k["unit"],
            f"{statistics.median(k['base']):.4g}",
            f"{statistics.median(k['this']):.4g}",
            ratio,
            f"{k['faster_pairs']} of {len(k['ratios'])}",
            f"{k['sign_test_p']:.3g}",
        )
    Console().print(table)


def entry(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="swarmdock bench compare",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "rev", metavar="REV", help="the revision to compare against (a commit, tag or branch)"
    )
    parser.add_argument(
        "--kernel",
        action="append",
        choices=KERNELS,
        help="a kernel to time (repeat; default hue, horizon and fusion)",
    )
    parser.add_argument("--pairs", type=int, default=6, help="alternating pairs per kernel (6)")
    parser.add_argument(
        "--frames", type=int, default=60, help="twin frames rendered for the kernels (60)"
    )
    parser.add_argument(
        "--repeats",
        type=int,
        default=15,
        help="passes over the frames a side, the fastest kept (15)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    for name in ("pairs", "frames", "repeats"):
        if getattr(args, name) < 1:
            parser.error(f"--{name}: at least 1")
    kernels = list(dict.fromkeys(args.kernel or ["hue", "horizon", "fusion"]))
    try:
        result = run(
            args.rev,
            kernels,
            pairs=args.pairs,
            frames=args.frames,
            repeats=args.repeats,
            progress=not args.json or sys.stderr.isatty(),
        )
    except SideFailed as exc:
        print(f"swarmdock bench compare: {exc}", file=sys.stderr)
        return 1
    except ToolError as exc:
        print(f"swarmdock bench compare: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(result))
    else:
        _table(result)
    return 0
