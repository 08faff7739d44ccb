"""``swarmdock eval-compare A.json B.json``: two detector runs on the same frames, frame by frame.

Each file is what ``swarmdock eval-detector --json`` printed (one set or several). Sets are
paired by their path and mounting (or, when each file holds one set, with each other), and
their frames by image. For the frames with a cap it counts where both found it, only A, only B
or neither; for the empty frames, where each fired. The exact McNemar test (a binomial test on
the frames where exactly one of the two succeeded or fired) says how likely a split at least as
uneven is if neither detector were better: a p-value under 0.05 is a difference that chance
alone rarely makes. On a few dozen frames a difference of two or three frames is usually
chance; the rates' 95 % Wilson intervals show the same. For mAP@0.5 the frames are resampled
together (a paired bootstrap, 2000 draws, seeded) for a 95 % interval of B - A.

Several runs a side (``--a A1.json --a A2.json --b B1.json --b B2.json``: a retraining's seeds,
say) are compared by their means instead: for caps found, empty frames firing and mAP@0.5, each
run's figure, B's mean less A's, and a 95 % interval from a bootstrap that draws the frames and,
apart, each side's runs (``stats.RunsDifference``). One training run a side cannot tell a
change from a seed (two seeds of one recipe differ as much as the changes of stop 52 did); this
counts that spread. Two or three runs a side measure it only roughly: give more where you can.

Exit status: 0 compared; 2 a file that cannot be read, is not eval-detector's JSON (or predates
its ``frame_outcomes``, stop 52), or sets whose frames or labels do not match.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

from swarmdock.tools.errors import ToolError
from swarmdock.tools.evaluate import OUTCOMES
from swarmdock.tools.stats import (
    ALPHA,
    Matches,
    Paired,
    RunsDifference,
    ap_runs_difference,
    mcnemar,
    paired_ap_difference,
    rate,
    rate_runs_difference,
)

#: outcomes of a frame with a cap, and of an empty one (difficult-only frames count in neither)
WITH_CAP = frozenset({"correct", "missed", "wrong_location"})
EMPTY = frozenset({"correct_empty", "false_positive"})


def read_runs(path: Path) -> list[dict[str, Any]]:
    """The per-set results in an eval-detector JSON file."""
    try:
        doc = json.loads(path.read_text())
    except OSError as exc:
        raise ToolError(f"{path}: cannot read it ({exc.strerror or exc})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ToolError(f"{path}: not JSON ({exc})") from None
    runs = doc.get("datasets", [doc]) if isinstance(doc, dict) else None
    if not isinstance(runs, list) or not runs or not all(isinstance(r, dict) for r in runs):
        raise ToolError(f"{path}: not the JSON of swarmdock eval-detector --json")
    for r in runs:
        outcomes = r.get("frame_outcomes")
        if "dataset" not in r or not isinstance(outcomes, dict):
            raise ToolError(
                f"{path}: a set without frame_outcomes (run swarmdock eval-detector --json "
                "again: its JSON has them since stop 52)"
            )
        bad = sorted({str(v) for v in outcomes.values()} - set(OUTCOMES))
        if bad:
            raise ToolError(f"{path}: {r['dataset']}: unknown frame outcome {bad[0]!r}")
        if "frame_matches" in r:
            r["frame_matches"] = _matches(path, r)
    return runs


def _matches(path: Path, run: dict[str, Any]) -> dict[str, Matches]:
    """A run's ``frame_matches`` checked: {image: (boxes, [(score, 0 or 1), ...])}."""
    raw = run["frame_matches"]
    try:
        if not isinstance(raw, dict):
            raise TypeError("not an object")
        out: dict[str, Matches] = {}
        for image, (n, found) in raw.items():
            pairs = [(float(sc), int(tp)) for sc, tp in found]
            if int(n) < 0 or any(tp not in (0, 1) for _, tp in pairs):
                raise ValueError(f"{image}: a count below 0 or a match other than 0 or 1")
            out[str(image)] = (int(n), pairs)
        return out
    except (TypeError, ValueError) as exc:
        raise ToolError(f"{path}: {run['dataset']}: bad frame_matches ({exc})") from None


def pair_runs(
    a: list[dict[str, Any]], b: list[dict[str, Any]]
) -> list[tuple[dict[str, Any], dict[str, Any]]]:
    def key(r: dict[str, Any]) -> tuple[str, str]:
        return str(r["dataset"]), str(r.get("mounting", ""))

    by_key = {key(r): r for r in b}
    pairs = [(r, by_key[key(r)]) for r in a if key(r) in by_key]
    if not pairs and len(a) == len(b) == 1:
        pairs = [(a[0], b[0])]  # one set each, found at different paths
    if not pairs:
        raise ToolError(
            "no set in both files (sets pair by path and mounting): "
            f"A has {sorted(map(key, a))}, B has {sorted(map(key, b))}"
        )
    return pairs


def compare_outcomes(a: dict[str, str], b: dict[str, str]) -> tuple[Paired, Paired]:
    """(caps found, empty frames firing), paired frame by frame."""
    found_a, found_b, fired_a, fired_b = _split(a, b)
    return mcnemar(found_a, found_b), mcnemar(fired_a, fired_b)


def _split(
    a: dict[str, str], b: dict[str, str]
) -> tuple[list[bool], list[bool], list[bool], list[bool]]:
    """Two runs' caps found and empty frames firing, frame by frame in image order (the frames
    with a cap, then the empty ones); refused when their frames or labels differ."""
    if set(a) != set(b):
        only = sorted(set(a) ^ set(b))
        raise ToolError(
            f"the two runs hold different frames ({len(only)} in one only, e.g. {only[0]!r}): "
            "compare runs on the same set (and the same --limit)"
        )
    found_a, found_b, fired_a, fired_b = [], [], [], []
    for image in sorted(a):
        oa, ob = a[image], b[image]
        if oa == "difficult_only" and ob == "difficult_only":
            continue
        if oa in WITH_CAP and ob in WITH_CAP:
            found_a.append(oa == "correct")
            found_b.append(ob == "correct")
        elif oa in EMPTY and ob in EMPTY:
            fired_a.append(oa == "false_positive")
            fired_b.append(ob == "false_positive")
        else:
            raise ToolError(
                f"{image}: labelled differently in the two runs ({oa} against {ob}): "
                "the sets' annotations differ"
            )
    return found_a, found_b, fired_a, fired_b


def verdict(p: Paired, *, what: str, good: bool) -> str:
    """One line on a paired split (``good``: more yes is better)."""
    if p.only_a == p.only_b:
        return f"the same {what}" if p.only_a == 0 else f"as many {what} each way"
    more = "A" if p.only_a > p.only_b else "B"
    diff = abs(p.only_a - p.only_b)
    better = more if good else ("B" if more == "A" else "A")
    sure = "a difference" if p.p_value < ALPHA else "within chance"
    return f"{more} {diff} more {what} (p = {p.p_value:.3g}: {sure}; better: {better})"


def compare(a_path: Path, b_path: Path) -> list[dict[str, Any]]:
    out = []
    for ra, rb in pair_runs(read_runs(a_path), read_runs(b_path)):
        found, fired = compare_outcomes(ra["frame_outcomes"], rb["frame_outcomes"])
        out.append(
            {
                "dataset": ra["dataset"],
                "dataset_b": rb["dataset"],
                "mounting": ra.get("mounting"),
                "caps_found": {
                    "a": rate(found.both + found.only_a, found.frames),
                    "b": rate(found.both + found.only_b, found.frames),
                    "paired": asdict(found),
                    "verdict": verdict(found, what="caps found", good=True),
                },
                "empty_frames_firing": {
                    "a": rate(fired.both + fired.only_a, fired.frames),
                    "b": rate(fired.both + fired.only_b, fired.frames),
                    "paired": asdict(fired),
                    "verdict": verdict(fired, what="empty frames firing", good=False),
                },
                "map50": _map50(ra, rb),
            }
        )
    return out


def _map50(ra: dict[str, Any], rb: dict[str, Any]) -> dict[str, Any]:
    """Both runs' mAP@0.5 and, where both carry their matches, the paired bootstrap's 95 %
    interval of B - A (the frames resampled together)."""
    out: dict[str, Any] = {"a": ra.get("map50"), "b": rb.get("map50")}
    ma, mb = ra.get("frame_matches"), rb.get("frame_matches")
    if ma is None or mb is None:
        out["interval"] = None  # a run from before stop 52's frame_matches
        return out
    images = sorted(ra["frame_outcomes"])  # the same in both (compare_outcomes checked)
    d = paired_ap_difference(_in_order(ra, images), _in_order(rb, images))
    out["interval"] = {
        "difference": round(d.difference, 4),
        "difference_95ci": [round(d.low, 4), round(d.high, 4)],
        "resamples": d.resamples,
        "beyond_chance": d.beyond_chance,
    }
    return out


def _in_order(run: dict[str, Any], images: list[str]) -> list[Matches]:
    """A run's ``frame_matches`` in ``images``' order; refused when they hold other frames than
    its ``frame_outcomes``."""
    matches = run["frame_matches"]
    if set(matches) != set(images):
        raise ToolError(f"{run['dataset']}: frame_matches and frame_outcomes hold other frames")
    return [matches[i] for i in images]


def group_sets(files: list[list[dict[str, Any]]]) -> list[list[dict[str, Any]]]:
    """The sets that every file holds, each as its runs in file order (sets pair by path and
    mounting, or, when every file holds one set, with each other)."""

    def key(r: dict[str, Any]) -> tuple[str, str]:
        return str(r["dataset"]), str(r.get("mounting", ""))

    keyed = [{key(r): r for r in runs} for runs in files]
    common = [k for k in keyed[0] if all(k in other for other in keyed[1:])]
    if common:
        return [[by_key[k] for by_key in keyed] for k in common]
    if all(len(runs) == 1 for runs in files):
        return [[runs[0] for runs in files]]
    raise ToolError(
        "no set in every file (sets pair by path and mounting): "
        + "; ".join(str(sorted(k)) for k in keyed)
    )


def _yes_per_frame(
    runs: list[dict[str, Any]],
) -> tuple[list[str], list[list[bool]], list[list[bool]]]:
    """The frames in order, and each run's caps found (frames with a cap) and firing (empty
    frames), every run checked against the first to hold the same frames, labelled alike."""
    first = runs[0]["frame_outcomes"]
    found, fired = [], []
    for r in runs:
        _, found_r, _, fired_r = _split(first, r["frame_outcomes"])
        found.append(found_r)
        fired.append(fired_r)
    return sorted(first), found, fired


def _runs_row(d: RunsDifference, *, what: str, good: bool, scale: float) -> dict[str, Any]:
    """One figure over several runs a side; ``scale`` turns a run's figure into the row's
    unit (frames for a rate; 1 for mAP, said as higher or lower)."""
    diff, low, high = d.difference, d.low, d.high
    if diff == 0 and low == high == 0:
        line = f"the same {what} on average"
    else:
        more = "B" if diff > 0 else "A"
        better = more if good else ("A" if more == "B" else "B")
        sure = "a difference" if d.beyond_chance else "within chance"
        amount = f"{abs(diff) * scale:.3g}"
        said = f"{more} {amount} more {what}" if scale != 1 else f"{more}'s {what} {amount} higher"
        line = (
            f"{said} on average (95 % interval of B - A {low * scale:+.3g} to "
            f"{high * scale:+.3g} over frames and runs: {sure}; better: {better})"
        )
    return {
        "a_runs": [round(v * scale, 4) for v in d.a_runs],
        "b_runs": [round(v * scale, 4) for v in d.b_runs],
        "difference": round(diff * scale, 4),
        "difference_95ci": [round(low * scale, 4), round(high * scale, 4)],
        "resamples": d.resamples,
        "beyond_chance": d.beyond_chance,
        "verdict": line,
    }


def compare_many(a_paths: list[Path], b_paths: list[Path]) -> list[dict[str, Any]]:
    """Several runs a side: each set's figures by run, and B's mean less A's with an interval
    over the frames and the runs."""
    files = [read_runs(p) for p in (*a_paths, *b_paths)]
    out = []
    for runs in group_sets(files):
        images, found, fired = _yes_per_frame(runs)
        k = len(a_paths)
        row: dict[str, Any] = {
            "dataset": runs[0]["dataset"],
            "mounting": runs[0].get("mounting"),
            "runs": {"a": k, "b": len(b_paths)},
            "map50": None,
        }
        for key, what, yes, good in (
            ("caps_found", "caps found", found, True),
            ("empty_frames_firing", "empty frames firing", fired, False),
        ):
            n = len(yes[0])
            row[key] = {"of": n} | (
                _runs_row(rate_runs_difference(yes[:k], yes[k:]), what=what, good=good, scale=n)
                if n
                else {}
            )
        if all("frame_matches" in r for r in runs):
            matches = [_in_order(r, images) for r in runs]
            row["map50"] = _runs_row(
                ap_runs_difference(matches[:k], matches[k:]), what="mAP@0.5", good=True, scale=1
            )
        out.append(row)
    return out


def _print_many(rows: list[dict[str, Any]], a: list[Path], b: list[Path]) -> None:
    console = Console(width=140)
    console.print("A: " + ", ".join(map(str, a)) + "\nB: " + ", ".join(map(str, b)))
    for r in rows:
        t = Table(title=f"{Path(r['dataset']).name or r['dataset']} ({r['mounting']})")
        for col in ("", "of", "A's runs", "B's runs", "B - A", "95 % interval"):
            t.add_column(col, justify="left" if not col else "right")
        for name, key in (
            ("caps found", "caps_found"),
            ("empty frames firing", "empty_frames_firing"),
            ("mAP@0.5", "map50"),
        ):
            x = r[key]
            if not x or "a_runs" not in x:
                continue
            t.add_row(
                name,
                str(x.get("of", "")),
                ", ".join(f"{v:.4g}" for v in x["a_runs"]),
                ", ".join(f"{v:.4g}" for v in x["b_runs"]),
                f"{x['difference']:+.3g}",
                f"{x['difference_95ci'][0]:+.3g} to {x['difference_95ci'][1]:+.3g}",
            )
        console.print(t)
        for name, key in (("caps", "caps_found"), ("empty frames", "empty_frames_firing")):
            if "verdict" in r[key]:
                console.print(f"  {name}: {r[key]['verdict']}")
        if r["map50"] is not None:
            console.print(f"  mAP@0.5: {r['map50']['verdict']}")
        else:
            console.print("  mAP@0.5: no interval (a run without frame_matches)")


def _print(rows: list[dict[str, Any]], a: Path, b: Path) -> None:
    console = Console(width=140)
    console.print(f"A: {a}\nB: {b}")
    for r in rows:
        t = Table(title=f"{Path(r['dataset']).name or r['dataset']} ({r['mounting']})")
        for col in ("", "A", "B", "both", "A only", "B only", "neither", "p"):
            t.add_column(col, justify="left" if not col else "right")
        for name, key in (
            ("caps found", "caps_found"),
            ("empty frames firing", "empty_frames_firing"),
        ):
            x = r[key]
            p = x["paired"]
            cells = [
                f"{s['count']}/{s['of']} ({s['rate_95ci'][0]:.2f}-{s['rate_95ci'][1]:.2f})"
                for s in (x["a"], x["b"])
            ]
            t.add_row(
                name,
                *cells,
                *(str(p[k]) for k in ("both", "only_a", "only_b", "neither")),
                f"{p['p_value']:.3g}",
            )
        console.print(t)
        console.print(f"  caps: {r['caps_found']['verdict']}")
        console.print(f"  empty frames: {r['empty_frames_firing']['verdict']}")
        m = r["map50"]
        if m["a"] is not None and m["b"] is not None:
            iv = m["interval"]
            console.print(
                f"  mAP@0.5: A {m['a']:.3f}, B {m['b']:.3f}"
                + (
                    " (no interval: a run without frame_matches)"
                    if iv is None
                    else f", B - A {iv['difference']:+.3f} (95 % interval "
                    f"{iv['difference_95ci'][0]:+.3f} to {iv['difference_95ci'][1]:+.3f}: "
                    + ("a difference)" if iv["beyond_chance"] else "within chance)")
                )
            )


def entry(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="swarmdock eval-compare",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "files",
        type=Path,
        nargs="*",
        metavar="A.json B.json",
        help="eval-detector --json of run A, then of run B (one run a side, frame by frame)",
    )
    parser.add_argument(
        "--a",
        dest="runs_a",
        type=Path,
        action="append",
        metavar="A.json",
        help="one run of A (repeat for several runs a side: a retraining's seeds); with --b",
    )
    parser.add_argument(
        "--b", dest="runs_b", type=Path, action="append", metavar="B.json", help="one run of B"
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    many = bool(args.runs_a or args.runs_b)
    if many and args.files:
        parser.error("give A.json B.json, or --a ... --b ..., not both")
    if many and not (args.runs_a and args.runs_b):
        parser.error("--a and --b: at least one run each")
    if not many and len(args.files) != 2:
        parser.error(f"two files, A.json B.json (got {len(args.files)}), or --a ... --b ...")
    try:
        rows = compare_many(args.runs_a, args.runs_b) if many else compare(*args.files)
    except ToolError as exc:
        print(f"swarmdock eval-compare: {exc}", file=sys.stderr)
        return 2
    if many:
        a = [str(x) for x in args.runs_a]
        b = [str(x) for x in args.runs_b]
        if args.json:
            print(json.dumps({"a": a, "b": b, "sets": rows}))
        else:
            _print_many(rows, args.runs_a, args.runs_b)
        return 0
    if args.json:
        print(json.dumps({"a": str(args.files[0]), "b": str(args.files[1]), "sets": rows}))
    else:
        _print(rows, *args.files)
    return 0
