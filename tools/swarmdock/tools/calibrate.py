"""``swarmdock calibrate-hue``: the hue detector's thresholds fitted to labelled frames of one's
own camera.

The defaults were chosen on the camera twin; another camera, lens, water and light move the
red band, the saturation and brightness floors and the shape checks. Given labelled frames (VOC
or YOLO, as ``eval-detector`` reads them), each set is split by a seeded draw into a
calibration part and a held-out part; Optuna's TPE sampler (seeded, one process: the same
frames and seed give the same parameters) searches the parameters of
:data:`SEARCH_SPACE` for the best mean over the sets of *success rate - fp_weight x
false-positive rate* on the calibration parts (``eval-detector``'s definitions), starting from
the defaults; the held-out parts then say whether that holds on frames the search never saw.
The parameters are written as a ``[services.hue.params]`` section of a vehicle file
(``swarmdock up --config``, ``swarmdock hue --config``) only when they beat the defaults on the
held-out frames.

Exit 0: calibrated and better on the held-out frames (written with ``--out``); 1: nothing
better than the defaults on the held-out frames (nothing written); 2: a bad argument or set.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from swarmdock.schemas.messages import Mounting
from swarmdock.tools.errors import ToolError
from swarmdock.tools.evaluate import add_mounting_option, mounting_of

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
    n_held = min(n - 1, max(1, round(n * holdout))) if holdout > 0 else 0
    return sorted(int(i) for i in order[n_held:]), sorted(int(i) for i in order[:n_held])


def figures(params: dict[str, Any], data: LabelledSet, indices: list[int]) -> Figures:
    """The hue detector with ``params`` on some frames of a set, scored as ``eval-detector``
    scores it."""
    from swarmdock.services.hue.detector import HueDetector
    from swarmdock.services.hue.params import HueParams
    from swarmdock.tools.evaluate import FrameResult, frame_metrics

    det = HueDetector(HueParams(**params))
    results = []
    for i in indices:
        d = det.detect(data.images[i], data.mounting)
        results.append(
            FrameResult(data.samples[i], [] if d is None else [(*d.box_raw_px, d.score)])
        )
    m = frame_metrics(results, decision_threshold=0.0, bands=False)
    return Figures(m["success_rate"], m["false_positive_rate"], len(indices))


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
        out[name] = v if spec[0] == "choice" else min(max(v, spec[1]), spec[2])
    return out


def calibrate(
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
                    figures(params, s, cal).objective(fp_weight)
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
    per_set = []
    for s, (cal, held) in zip(sets, parts, strict=True):
        row: dict[str, Any] = {"dataset": str(s.path), "mounting": s.mounting.value}
        for part, idx in (("calibration", cal), ("held_out", held)):
            if not idx:
                continue
            for name, p in (("default", base), ("calibrated", chosen)):
                f = figures(p, s, idx)
                row[f"{part}_{name}"] = {
                    "frames": f.frames,
                    "success_rate": round(f.success_rate, 4),
                    "false_positive_rate": round(f.false_positive_rate, 4),
                    "objective": round(f.objective(fp_weight), 4),
                }
        per_set.append(row)

    def mean_of(key: str) -> float | None:
        vals = [r[key]["objective"] for r in per_set if key in r]
        return round(float(np.mean(vals)), 4) if vals else None

    held_default, held_calibrated = mean_of("held_out_default"), mean_of("held_out_calibrated")
    return {
        "trials": trials,
        "seed": seed,
        "holdout": holdout,
        "fp_weight": fp_weight,
        "objective": f"mean over the sets of success_rate - {fp_weight:g} x false_positive_rate",
        "calibration_default": mean_of("calibration_default"),
        "calibration_calibrated": mean_of("calibration_calibrated"),
        "held_out_default": held_default,
        "held_out_calibrated": held_calibrated,
        "better_on_held_out": (
            held_default is not None
            and held_calibrated is not None
            and held_calibrated > held_default
        ),
        "params": {k: _plain(v) for k, v in sorted(chosen.items())},
        "sets": per_set,
    }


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


def vehicle_section(result: dict[str, Any]) -> str:
    """The chosen parameters as a vehicle file's ``[services.hue.params]`` section."""
    lines = [
        "# swarmdock calibrate-hue: "
        + ", ".join(str(s["dataset"]) for s in result["sets"])
        + f" (seed {result['seed']}, {result['trials']} trials); {result['objective']}: held-out "
        f"{result['held_out_default']} (defaults) -> {result['held_out_calibrated']}",
        "[services.hue.params]",
    ]
    lines += [f"{k} = {_toml_value(v)}" for k, v in result["params"].items()]
    return "\n".join(lines) + "\n"


def _fixed(pairs: list[str]) -> dict[str, Any]:
    from swarmdock.tools.evaluate import hue_params, key_values

    raw = key_values(pairs)
    parsed = hue_params(raw)
    return {k: getattr(parsed, k) for k in raw}


def entry(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="swarmdock calibrate-hue",
        description=(__doc__ or "").split("\n\n", 1)[1],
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
    parser.add_argument("--trials", type=int, default=100, help="parameter sets tried (100)")
    parser.add_argument("--seed", type=int, default=0, help="the search's and the split's seed")
    parser.add_argument(
        "--holdout",
        type=float,
        default=0.5,
        help="share of each set kept out of the search, to check the result on (0.5)",
    )
    parser.add_argument(
        "--fp-weight",
        type=float,
        default=1.0,
        help="what a false-positive frame costs against a found cap (1: the model card's rule; "
        "raise it where a false alarm is worse than a miss)",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a hue parameter held fixed, not searched (your lens's focal_px, camera_tilt_rad, "
        "cap_above_camera_m, roi_mode...)",
    )
    parser.add_argument("--limit", type=int, help="use only the first N images of each set")
    parser.add_argument(
        "--out",
        type=Path,
        help="write the [services.hue.params] section here when it beats the defaults on the "
        "held-out frames",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    if args.trials < 1:
        parser.error("--trials must be at least 1")
    if not 0.0 < args.holdout < 1.0:
        parser.error("--holdout must be between 0 and 1 (exclusive)")
    if not (args.fp_weight >= 0 and math.isfinite(args.fp_weight)):
        parser.error("--fp-weight must be a number >= 0")
    if args.limit is not None and args.limit < 2:
        parser.error("--limit must be at least 2")
    mountings = args.mounting or []
    if len(mountings) not in (0, 1, len(args.dataset)):
        parser.error("give --mounting once, or once per --dataset")
    missing = next((p for p in args.dataset if not p.is_dir()), None)
    if missing is not None:
        print(f"calibrate-hue: --dataset {missing}: no such folder", file=sys.stderr)
        return 2
    try:
        fixed = _fixed(args.set)
        sets = [
            load_set(p, mounting_of(p, i, mountings), args.limit)
            for i, p in enumerate(args.dataset)
        ]
        result = _run(args, sets, fixed)
    except ToolError as exc:
        print(f"calibrate-hue: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(result))
    else:
        _print(result)
    if not result["better_on_held_out"]:
        print(
            "calibrate-hue: nothing better than the defaults on the held-out frames"
            + ("; nothing written" if args.out else ""),
            file=sys.stderr,
        )
        return 1
    if args.out is not None:
        try:
            args.out.write_text(vehicle_section(result))
        except OSError as exc:
            print(f"calibrate-hue: --out {args.out}: {exc.strerror}", file=sys.stderr)
            return 2
        print(f"calibrate-hue: wrote {args.out}", file=sys.stderr)
    return 0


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

        return calibrate(
            sets,
            trials=args.trials,
            seed=args.seed,
            holdout=args.holdout,
            fp_weight=args.fp_weight,
            fixed=fixed,
            on_trial=on_trial,
        )


def _print(result: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    t = Table(title=f"hue calibration: {result['objective']}")
    for col in ("set", "part", "frames", "defaults: success / FP", "calibrated: success / FP"):
        t.add_column(col)
    for s in result["sets"]:
        for part in ("calibration", "held_out"):
            d, c = s.get(f"{part}_default"), s.get(f"{part}_calibrated")
            if d is None or c is None:
                continue
            t.add_row(
                Path(s["dataset"]).name,
                part.replace("_", "-"),
                str(d["frames"]),
                f"{d['success_rate']:.1%} / {d['false_positive_rate']:.1%}",
                f"{c['success_rate']:.1%} / {c['false_positive_rate']:.1%}",
            )
    Console().print(t)
    print(vehicle_section(result), end="")  # as written: rich would wrap its comment line
