"""``swarmdock calibrate-hue`` and ``calibrate-nn``: a detector fitted to labelled frames of
one's own camera.

The defaults were chosen on our renderers; another camera, lens, water and light move what
separates a cap from the rest. Given labelled frames (VOC or YOLO, as ``eval-detector`` reads
them), each set is split by a seeded draw into a calibration part and a held-out part. The
objective is the model card's rule: the mean over the sets of *success rate - fp_weight x
false-positive rate* (``eval-detector``'s definitions) on the calibration parts; the held-out
parts then say whether the result holds on frames the search never saw, and a vehicle file's
section (``swarmdock up --config``, ``swarmdock <service> --config``) is written only when it
beats the defaults there. The held-out frames are also paired, defaults against calibrated
(``held_out_paired``: the exact McNemar test of ``swarmdock eval-compare``), and the verdict
said in a line (``held_out_paired_verdict``: better, worse, a trade or within chance): on a
hundred held-out frames a better objective is often chance.

* ``calibrate-hue``: Optuna's TPE sampler (seeded, one process: the same frames and seed give
  the same parameters) searches the hue parameters of :data:`SEARCH_SPACE`, starting from the
  defaults; writes ``[services.hue.params]``.
* ``calibrate-nn``: the network's decision threshold (``score_threshold``), swept over
  ``--thresholds`` on its scores of every frame (the network and its verifier run once a frame);
  writes ``[services.nn]``.

Exit 0: calibrated and better on the held-out frames (written with ``--out``); 1: nothing
better than the defaults on the held-out frames (nothing written); 2: a bad argument or set.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from swarmdock.schemas.errors import SwarmdockError
from swarmdock.schemas.messages import Mounting
from swarmdock.tools.dataset import info as read_info
from swarmdock.tools.errors import ToolError
from swarmdock.tools.evaluate import add_mounting_option, mounting_of
from swarmdock.tools.stats import ALPHA, Paired

#: what the search may change, with its range: (kind, low, high) for "int" / "float", or
#: ("choice", options). Everything else (the lens and mast calibration: ``focal_px``,
#: ``camera_tilt_rad``, ``cap_above_camera_m``; the ROI) stays as given (``--set``) or default.
SEARCH_SPACE: dict[str, tuple[Any, ...]] = {
    "hue_low_max": ("int", 2, 22),  # the red band: hue <= this ...
    "hue_high_min": ("int", 158, 179),  # ... or >= this (OpenCV hue, 0..180)
    "sat_min": ("int", 40, 220),
    "val_min": ("int", 20, 180),
    "min_area_px": ("int", 3, 40),
    "min_aspect": ("float", 0.1, 0.7),
    "max_aspect": ("float", 1.0, 4.0),
    "max_area_high_px": ("int", 200, 6000),
    "geometry_checks": ("choice", (True, False)),
    "geometry": ("choice", ("calibrated", "horizon")),
    "width_ratio_min": ("float", 0.2, 0.8),
    "width_ratio_max": ("float", 1.3, 4.0),
    "min_height_excess": ("float", 0.0, 0.4),
    "min_sat_contrast": ("float", 0.0, 80.0),
    # which blob is the cap (stop 51): the learned scorer's or the rules' choice, and the
    # score from which the scorer's best blob is a detection
    "selection": ("choice", ("learned", "rules")),
    "score_min": ("float", 0.3, 0.95),
}


@dataclass
class LabelledSet:
    """One set's frames in memory (decoded once: every trial runs the detector on all)."""

    path: Path
    mounting: Mounting
    samples: list[Any]
    images: list[np.ndarray]


@dataclass(frozen=True)
class Figures:
    success_rate: float
    false_positive_rate: float
    frames: int
    #: each frame's outcome (``evaluate.OUTCOMES``), in the order of the indices scored: what
    #: pairs the defaults' frames with the calibrated ones' (``summary``)
    outcomes: tuple[str, ...] = ()

    def objective(self, fp_weight: float) -> float:
        return self.success_rate - fp_weight * self.false_positive_rate


def load_set(path: Path, mounting: Mounting, limit: int | None) -> LabelledSet:
    from swarmdock.tools.dataset import DatasetError, read

    try:
        samples = read(path)[:limit]
    except DatasetError as exc:
        raise ToolError(f"--dataset {path}: {exc}") from None
    if len(samples) < 2:
        raise ToolError(f"--dataset {path}: {len(samples)} annotated image(s); at least 2")
    images = []
    for s in samples:
        img = cv2.imread(str(s.image_path))
        if img is None:
            raise ToolError(f"{s.image_path}: cannot read image")
        images.append(img)
    return LabelledSet(path, mounting, samples, images)


def split(n: int, holdout: float, seed: int) -> tuple[list[int], list[int]]:
    """Calibration and held-out indices of a set of ``n`` frames (a seeded draw, so frames of
    one video or one scene spread over both parts; at least one frame in each)."""
    order = np.random.default_rng(seed).permutation(n)
    n_held = min(n - 1, max(1, round(n * holdout)))
    return sorted(int(i) for i in order[n_held:]), sorted(int(i) for i in order[:n_held])


def hue_figures(params: dict[str, Any], data: LabelledSet, indices: list[int]) -> Figures:
    """The hue detector with ``params`` on some frames of a set, scored as ``eval-detector``
    scores it."""
    from swarmdock.services.hue.detector import HueDetector
    from swarmdock.services.hue.params import HueParams
    from swarmdock.tools.evaluate import FrameResult

    det = HueDetector(HueParams(**params))
    results = []
    for i in indices:
        d = det.detect(data.images[i], data.mounting)
        results.append(
            FrameResult(data.samples[i], [] if d is None else [(*d.box_raw_px, d.score)])
        )
    return figures_of(results, 0.0)


def figures_of(results: list[Any], threshold: float) -> Figures:
    from swarmdock.tools.evaluate import frame_metrics, frame_outcome

    m = frame_metrics(results, decision_threshold=threshold, bands=False)
    outcomes = tuple(frame_outcome(r, decision_threshold=threshold)[0] for r in results)
    return Figures(m["success_rate"], m["false_positive_rate"], len(results), outcomes)


def suggest(trial: Any, fixed: dict[str, Any]) -> dict[str, Any]:
    out = dict(fixed)
    for name, spec in SEARCH_SPACE.items():
        if name in fixed:
            continue
        if spec[0] == "int":
            out[name] = trial.suggest_int(name, spec[1], spec[2])
        elif spec[0] == "float":
            out[name] = trial.suggest_float(name, spec[1], spec[2])
        else:
            out[name] = trial.suggest_categorical(name, list(spec[1]))
    return out


def defaults_in_space(fixed: dict[str, Any]) -> dict[str, Any]:
    """The default parameters as a first trial (so the search never ends below them), each
    clipped into its range."""
    from swarmdock.services.hue.params import HueParams

    base = HueParams(**fixed)
    out: dict[str, Any] = {}
    for name, spec in SEARCH_SPACE.items():
        if name in fixed:
            continue
        v = getattr(base, name)
        if name == "score_min" and v is None:  # the scorer's own threshold
            from swarmdock.services.hue.scorer import scorer_at

            v = scorer_at(base.scorer_path).threshold
        out[name] = v if spec[0] == "choice" else min(max(v, spec[1]), spec[2])
    return out


def search_hue(
    sets: list[LabelledSet],
    *,
    trials: int,
    seed: int,
    holdout: float,
    fp_weight: float,
    fixed: dict[str, Any],
    on_trial: Callable[[int, float], None] | None = None,
) -> dict[str, Any]:
    """Search; return the chosen parameters and every figure (see the module's docstring)."""
    import optuna

    parts = [split(len(s.samples), holdout, seed + k) for k, s in enumerate(sets)]

    def mean_objective(params: dict[str, Any]) -> float:
        return float(
            np.mean(
                [
                    hue_figures(params, s, cal).objective(fp_weight)
                    for s, (cal, _) in zip(sets, parts, strict=True)
                ]
            )
        )

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(direction="maximize", sampler=optuna.samplers.TPESampler(seed=seed))
    study.enqueue_trial(defaults_in_space(fixed))

    def objective(trial: Any) -> float:
        value = mean_objective(suggest(trial, fixed))
        if on_trial is not None:
            on_trial(trial.number, value)
        return value

    study.optimize(objective, n_trials=trials)
    chosen = {**fixed, **study.best_trial.params}
    base = dict(fixed)
    result = summary(
        sets,
        parts,
        lambda k, idx: (hue_figures(base, sets[k], idx), hue_figures(chosen, sets[k], idx)),
        fp_weight=fp_weight,
    )
    params = {k: _plain(v) for k, v in sorted(chosen.items())}
    return {"trials": trials, "seed": seed, "holdout": holdout, **result, "params": params}


#: both figures (defaults, calibrated) on some frames (indices) of the k-th set
Scorer = Callable[[int, list[int]], tuple["Figures", "Figures"]]


def summary(
    sets: list[LabelledSet],
    parts: list[tuple[list[int], list[int]]],
    score: Scorer,
    *,
    fp_weight: float,
) -> dict[str, Any]:
    """Defaults against calibrated on each set's two parts (``score``: both figures on some of a
    set's frames), and whether the calibrated ones are better on the held-out frames."""
    from swarmdock.tools.eval_compare import compare_outcomes

    per_set = []
    #: the held-out frames of every set, the defaults' outcome and the calibrated one's
    held_pairs: tuple[dict[str, str], dict[str, str]] = ({}, {})
    for k, (s, (cal, held)) in enumerate(zip(sets, parts, strict=True)):
        row: dict[str, Any] = {"dataset": str(s.path), "mounting": s.mounting.value}
        for part, idx in (("calibration", cal), ("held_out", held)):
            both = score(k, idx)
            if part == "held_out":
                for side, f in zip(held_pairs, both, strict=True):
                    side.update({f"{k}:{i}": o for i, o in zip(idx, f.outcomes, strict=True)})
            for name, f in zip(("default", "calibrated"), both, strict=True):
                row[f"{part}_{name}"] = {
                    "frames": f.frames,
                    "success_rate": round(f.success_rate, 4),
                    "false_positive_rate": round(f.false_positive_rate, 4),
                    "objective": round(f.objective(fp_weight), 4),
                }
        per_set.append(row)

    def mean_of(key: str) -> float:
        return round(float(np.mean([r[key]["objective"] for r in per_set])), 4)

    found, fired = compare_outcomes(*held_pairs)
    return {
        "fp_weight": fp_weight,
        "objective": f"mean over the sets of success_rate - {fp_weight:g} x false_positive_rate",
        "calibration_default": mean_of("calibration_default"),
        "calibration_calibrated": mean_of("calibration_calibrated"),
        "held_out_default": mean_of("held_out_default"),
        "held_out_calibrated": mean_of("held_out_calibrated"),
        "better_on_held_out": mean_of("held_out_calibrated") > mean_of("held_out_default"),
        # the held-out frames of all sets paired, the defaults (a) against the calibrated
        # (b): on a few hundred frames a better objective can be chance (eval-compare's test)
        "held_out_paired": {"caps_found": asdict(found), "empty_frames_firing": asdict(fired)},
        "held_out_paired_verdict": paired_verdict(found, fired),
        "sets": per_set,
    }


def paired_verdict(found: Paired, fired: Paired) -> str:
    """What the held-out frames say of b (calibrated) against a (defaults), by more than chance
    (p < 0.05): "better" (more caps found or fewer empty frames firing, and not the reverse on
    the other), "worse", "a trade" (better on one, worse on the other) or "within chance"."""
    gain = (found.only_b > found.only_a and found.p_value < ALPHA) or (
        fired.only_a > fired.only_b and fired.p_value < ALPHA
    )
    loss = (found.only_a > found.only_b and found.p_value < ALPHA) or (
        fired.only_b > fired.only_a and fired.p_value < ALPHA
    )
    if gain and loss:
        return "a trade"
    return "better" if gain else "worse" if loss else "within chance"


def paired_line(result: dict[str, Any]) -> str:
    """The held-out frames' paired figures in one line (defaults -> calibrated)."""
    p = result["held_out_paired"]
    found, fired = p["caps_found"], p["empty_frames_firing"]
    caps = found["only_b"] - found["only_a"]
    empty = fired["only_b"] - fired["only_a"]
    return (
        f"held-out frames, defaults -> calibrated: {caps:+d} caps found (p = "
        f"{found['p_value']:.3g}), {empty:+d} empty frames firing (p = {fired['p_value']:.3g})"
        + f": {result['held_out_paired_verdict']}"
    )


def _plain(v: Any) -> Any:
    return round(v, 4) if isinstance(v, float) else v


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ToolError(f"cannot write {v!r} to TOML")
        return repr(v)
    return json.dumps(str(v))  # a TOML basic string is a JSON string


def vehicle_section(tool: str, section: str, result: dict[str, Any]) -> str:
    """The chosen parameters as a vehicle file's ``section`` (``services.hue.params``, ...)."""
    how = f"seed {result['seed']}" + (f", {result['trials']} trials" if "trials" in result else "")
    lines = [
        f"# swarmdock {tool}: "
        + ", ".join(str(s["dataset"]) for s in result["sets"])
        + f" ({how}); {result['objective']}: held-out "
        f"{result['held_out_default']} (defaults) -> {result['held_out_calibrated']}",
        f"[{section}]",
    ]
    lines += [f"{k} = {_toml_value(v)}" for k, v in result["params"].items()]
    return "\n".join(lines) + "\n"


def _fixed(pairs: list[str]) -> dict[str, Any]:
    from swarmdock.tools.evaluate import hue_params, key_values

    raw = key_values(pairs)
    parsed = hue_params(raw)
    return {k: getattr(parsed, k) for k in raw}


#: the decision thresholds ``calibrate-nn`` tries by default: 0.20 to 0.90 by 0.05 (the model
#: card's rule looked at 0.30-0.80)
THRESHOLDS = tuple(round(0.2 + 0.05 * i, 2) for i in range(15))


def nn_results(data: LabelledSet, detect: Callable[[np.ndarray], list[Any]]) -> list[Any]:
    """Every frame's candidate boxes with their scores (the threshold is applied after)."""
    from swarmdock.tools.evaluate import FrameResult

    return [FrameResult(s, detect(img)) for s, img in zip(data.samples, data.images, strict=True)]


def threshold_figures(results: list[Any], indices: list[int], threshold: float) -> Figures:
    return figures_of([results[i] for i in indices], threshold)


def calibrate_threshold(
    sets: list[LabelledSet],
    results: list[list[Any]],
    *,
    thresholds: tuple[float, ...],
    own: float,
    seed: int,
    holdout: float,
    fp_weight: float,
) -> dict[str, Any]:
    """The threshold with the best objective on the calibration parts (a tie goes to the one
    nearest the model's own), against the model's own threshold."""
    parts = [split(len(s.samples), holdout, seed + k) for k, s in enumerate(sets)]

    def mean_objective(t: float) -> float:
        return float(
            np.mean(
                [
                    threshold_figures(r, cal, t).objective(fp_weight)
                    for r, (cal, _) in zip(results, parts, strict=True)
                ]
            )
        )

    scores = {t: mean_objective(t) for t in thresholds}
    best = max(thresholds, key=lambda t: (round(scores[t], 9), -abs(t - own)))
    result = summary(
        sets,
        parts,
        lambda k, idx: (
            threshold_figures(results[k], idx, own),
            threshold_figures(results[k], idx, best),
        ),
        fp_weight=fp_weight,
    )
    return {
        "seed": seed,
        "holdout": holdout,
        "default_threshold": round(own, 4),
        "calibration_by_threshold": {f"{t:g}": round(v, 4) for t, v in scores.items()},
        **result,
        "params": {"score_threshold": best},
    }


def _parser(
    tool: str, summary_line: str, section: str, *, holdout: float = 0.5
) -> argparse.ArgumentParser:
    """The options the calibrating tools take."""
    parser = argparse.ArgumentParser(
        prog=f"swarmdock {tool}",
        description=summary_line + "\n\n" + (__doc__ or "").split("\n\n", 1)[1],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--dataset",
        type=Path,
        action="append",
        required=True,
        help="a labelled set of your camera's frames, VOC or YOLO (repeat: several sets, "
        "weighed alike)",
    )
    add_mounting_option(parser)
    parser.add_argument("--seed", type=int, default=0, help="the search's and the split's seed")
    parser.add_argument(
        "--holdout",
        type=float,
        default=holdout,
        help=f"share of each set kept out of the search, to check the result on ({holdout:g})",
    )
    parser.add_argument(
        "--fp-weight",
        type=float,
        default=1.0,
        help="what a false-positive frame costs against a found cap (1: the model card's rule; "
        "raise it where a false alarm is worse than a miss)",
    )
    parser.add_argument("--limit", type=int, help="use only the first N images of each set")
    parser.add_argument(
        "--out",
        type=Path,
        help=f"write the [{section}] section here when it beats the defaults on the held-out "
        "frames",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    return parser


def _check(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    if not 0.0 < args.holdout < 1.0:
        parser.error("--holdout must be between 0 and 1 (exclusive)")
    if not (args.fp_weight >= 0 and math.isfinite(args.fp_weight)):
        parser.error("--fp-weight must be a number >= 0")
    if args.limit is not None and args.limit < 2:
        parser.error("--limit must be at least 2")
    if len(args.mounting or []) not in (0, 1, len(args.dataset)):
        parser.error("give --mounting once, or once per --dataset")


def _sets(args: argparse.Namespace) -> list[LabelledSet]:
    missing = next((p for p in args.dataset if not p.is_dir()), None)
    if missing is not None:
        raise ToolError(f"--dataset {missing}: no such folder")
    return [
        load_set(p, mounting_of(i, args.mounting or [], read_info(p)), args.limit)
        for i, p in enumerate(args.dataset)
    ]


def _finish(
    tool: str,
    section: str,
    args: argparse.Namespace,
    result: dict[str, Any],
    *,
    force: bool = False,
) -> int:
    """Print the result; write the section when it is better on the held-out frames (or
    anyway, with ``force``: the exit code still says it was not)."""
    if args.json:
        print(json.dumps(result))
    else:
        _print(tool, section, result)
    code = 0
    print(f"{tool}: {paired_line(result)}", file=sys.stderr)
    verdict = result["held_out_paired_verdict"]
    if result["better_on_held_out"] and verdict == "within chance":
        print(
            f"{tool}: better on the held-out frames by the objective, but within chance on "
            "them: label more frames (caps and empty water) to be sure",
            file=sys.stderr,
        )
    elif result["better_on_held_out"] and verdict == "a trade":
        print(
            f"{tool}: on the held-out frames a trade: more caps found and more empty frames "
            "firing, or fewer of both, each beyond chance (--fp-weight sets the exchange)",
            file=sys.stderr,
        )
    if not result["better_on_held_out"]:
        print(
            f"{tool}: nothing better than the defaults on the held-out frames"
            + (
                ("; written anyway (--force)" if force else "; nothing written") if args.out else ""
            ),
            file=sys.stderr,
        )
        if not force:
            return 1
        code = 1
    if args.out is not None:
        try:
            args.out.write_text(vehicle_section(tool, section, result))
        except OSError as exc:
            print(f"{tool}: --out {args.out}: {exc.strerror}", file=sys.stderr)
            return 2
        print(f"{tool}: wrote {args.out}", file=sys.stderr)
    return code


HUE_SECTION = "services.hue.params"


def entry(argv: list[str]) -> int:
    tool = "calibrate-hue"
    parser = _parser(
        tool, "The hue detector's thresholds fitted to labelled frames of one's own camera.",
        HUE_SECTION,
    )  # fmt: skip
    parser.add_argument("--trials", type=int, default=100, help="parameter sets tried (100)")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a hue parameter held fixed, not searched (your lens's focal_px, camera_tilt_rad, "
        "cap_above_camera_m, roi_mode...)",
    )
    args = parser.parse_args(argv)
    if args.trials < 1:
        parser.error("--trials must be at least 1")
    _check(parser, args)
    try:
        fixed = _fixed(args.set)
        result = _run(args, _sets(args), fixed)
    except ToolError as exc:
        print(f"{tool}: {exc}", file=sys.stderr)
        return 2
    return _finish(tool, HUE_SECTION, args, result)


NN_SECTION = "services.nn"


def entry_nn(argv: list[str]) -> int:
    tool = "calibrate-nn"
    parser = _parser(
        tool, "The network's decision threshold chosen on labelled frames of one's own camera.",
        NN_SECTION,
    )  # fmt: skip
    parser.add_argument("--model", type=Path, help="ONNX model (default: the shipped one)")
    parser.add_argument(
        "--verifier", type=Path, help="the second look at its boxes (default: the shipped one)"
    )
    parser.add_argument(
        "--no-verifier", action="store_true", help="the detector alone (verify = false)"
    )
    parser.add_argument(
        "--thresholds",
        type=float,
        nargs="+",
        default=list(THRESHOLDS),
        help="the thresholds tried (default 0.2 to 0.9 by 0.05)",
    )
    parser.add_argument("--threads", type=int, default=1, help="onnxruntime threads (1)")
    args = parser.parse_args(argv)
    _check(parser, args)
    if not all(0.0 <= t <= 1.0 for t in args.thresholds):  # nan too
        parser.error("--thresholds: scores, from 0 to 1")
    if args.threads < 1:
        parser.error("--threads must be at least 1")
    try:
        result = _run_nn(args, _sets(args))
    except (ToolError, SwarmdockError, OSError) as exc:
        print(f"{tool}: {exc}", file=sys.stderr)
        return 2
    return _finish(tool, NN_SECTION, args, result)


def network_results(
    sets: list[LabelledSet],
    *,
    model: Path | None,
    verifier: Path | None,
    threads: int,
    overrides: dict[str, str] | None = None,
    what: str = "the network on every frame",
) -> tuple[list[list[Any]], float]:
    """Every frame's candidate boxes from one network (a progress bar on stderr), and the
    decision threshold its card chose."""
    from rich.console import Console
    from rich.progress import Progress

    from swarmdock.tools.evaluate import make_detector

    detectors: dict[Mounting, tuple[Callable[[np.ndarray], list[Any]], float]] = {}
    results = []
    with Progress(console=Console(stderr=True), transient=True) as bar:
        task = bar.add_task(what, total=sum(len(s.images) for s in sets))
        for s in sets:
            if s.mounting not in detectors:  # (a model loads once per mounting)
                detectors[s.mounting] = make_detector(
                    "nn",
                    mounting=s.mounting,
                    model=model,
                    verifier=verifier,
                    threads=threads,
                    overrides=overrides,
                )
            detect = detectors[s.mounting][0]

            def counted(img: np.ndarray, detect: Any = detect) -> list[Any]:
                bar.advance(task)
                return list(detect(img))

            results.append(nn_results(s, counted))
    return results, next(iter(detectors.values()))[1]


def _run_nn(args: argparse.Namespace, sets: list[LabelledSet]) -> dict[str, Any]:
    results, own = network_results(
        sets,
        model=args.model,
        verifier=args.verifier,
        threads=args.threads,
        overrides={"verify": "false"} if args.no_verifier else {},
    )
    result = calibrate_threshold(
        sets,
        results,
        thresholds=tuple(sorted(set(args.thresholds))),
        own=own,
        seed=args.seed,
        holdout=args.holdout,
        fp_weight=args.fp_weight,
    )
    # the threshold belongs to the model and verifier it was chosen for
    chosen = dict(result["params"])
    if args.model is not None:
        chosen["model_path"] = str(args.model.resolve())
    if args.no_verifier:
        chosen["verify"] = False
    elif args.verifier is not None:
        chosen["verifier_path"] = str(args.verifier.resolve())
    result["params"] = chosen
    return result


def _run(
    args: argparse.Namespace, sets: list[LabelledSet], fixed: dict[str, Any]
) -> dict[str, Any]:
    from rich.console import Console
    from rich.progress import Progress

    with Progress(console=Console(stderr=True), transient=True) as bar:
        task = bar.add_task("calibrating the hue detector", total=args.trials)
        best = [-math.inf]

        def on_trial(_n: int, value: float) -> None:
            best[0] = max(best[0], value)
            bar.update(
                task, advance=1, description=f"calibrating the hue detector (best {best[0]:.3f})"
            )

        return search_hue(
            sets,
            trials=args.trials,
            seed=args.seed,
            holdout=args.holdout,
            fp_weight=args.fp_weight,
            fixed=fixed,
            on_trial=on_trial,
        )


def _print(tool: str, section: str, result: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    def figures(f: dict[str, Any]) -> str:
        text = f"{f['success_rate']:.1%} / {f['false_positive_rate']:.1%}"
        return text + (f" / {f['map50']:.3f}" if "map50" in f else "")

    maps = " / mAP@0.5" if "map50" in result["sets"][0]["held_out_default"] else ""
    t = Table(title=f"{tool}: {result['objective']}")
    for col in ("set", "part", "frames", f"defaults: success / FP{maps}",
                f"calibrated: success / FP{maps}"):  # fmt: skip
        t.add_column(col)
    for s in result["sets"]:
        for part in ("calibration", "held_out"):
            d, c = s[f"{part}_default"], s[f"{part}_calibrated"]
            t.add_row(
                Path(s["dataset"]).name, part.replace("_", "-"), str(d["frames"]), figures(d),
                figures(c),
            )  # fmt: skip
    Console().print(t)
    if result["better_on_held_out"]:  # as it is written (rich would wrap its comment line)
        print(vehicle_section(tool, section, result), end="")
