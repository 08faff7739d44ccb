"""``swarmdock eval-detector``: a detector against a labelled dataset (VOC or YOLO).

Frame-level breakdown as in the paper's Tables 2 and 3, plus precision, recall, centre error,
COCO-style mAP@0.5 and mAP@[.5:.95] (pycocotools) and the detector's own frames per second.

Definitions (also printed with ``--help``):

* a frame is *annotated non-empty* when it has at least one box not marked difficult, *empty*
  when it has no box at all; frames whose only boxes are difficult (tiny, far caps) are counted
  apart (``difficult_only``) and left out of the rates, as VOC leaves difficult objects out;
* a detection is *correct* when its centre lies inside a ground-truth box (grown by 25 %, at
  least 3 px); a non-empty frame without a correct detection is *missed*;
* ``false_positive_frames``: empty frames with a detection; ``precision`` = correct detections /
  frames with a detection; ``recall`` = ``success_rate`` = correct non-empty / annotated non-empty;
* ``bands``: the success rate by the distance of a frame's nearest annotated cap (0-2, 2-5,
  5-10, 10+ m) where the set records distances (ours do), else by the cap's width in pixels;
* ``success_rate_95ci``, ``false_positive_rate_95ci``: the rates' 95 % Wilson intervals (on a
  few dozen frames one frame moves a rate by several points); ``map50_95ci``: mAP@0.5's, from
  resampling the frames (a bootstrap, 1000 draws, seeded);
* ``frame_outcomes``: each frame's outcome by its image's path in the set (``correct``,
  ``missed``, ``wrong_location``, ``correct_empty``, ``false_positive``, ``difficult_only``):
  ``swarmdock eval-compare A.json B.json`` pairs two runs frame by frame;
* ``frame_matches``: each frame's detections matched to its boxes at IoU 0.5 as COCO matches
  them (what ``eval-compare`` resamples for an interval of the mAP@0.5 difference);
* ``domain``: ``in-domain`` for a set made by one of the renderers the network trains on (it
  carries a ``swarmdock-dataset.json`` naming the camera twin or the lake camera),
  ``cross-domain`` otherwise: other cameras' sets, and the harbour camera's, which no detector
  trains on.

Several ``--dataset`` options are evaluated side by side (one ``--mounting`` for all, or one per
set; a generated set knows its own mounting). ``--set KEY=VALUE`` overrides a detector parameter, as
the service's settings do (hue: any of its parameters; nn: ``roi_mode``, ``horizon_margin_top``,
``verify``: the second look at its boxes, on unless ``false``; ``--verifier`` names another).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np
from rich.console import Console
from rich.progress import Progress
from rich.table import Table

from swarmdock.schemas.errors import SwarmdockError
from swarmdock.schemas.messages import Mounting
from swarmdock.tools.dataset import EVALUATION_ONLY, Box, Sample, read
from swarmdock.tools.dataset import info as read_info
from swarmdock.tools.errors import ToolError
from swarmdock.tools.stats import ap_interval, wilson

if TYPE_CHECKING:
    from swarmdock.services.hue.params import HueParams

#: (x0, y0, x1, y1, score) in raw-frame pixels
RawBox = tuple[float, float, float, float, float]
DetectFn = Callable[[np.ndarray], list[RawBox]]


def make_detector(
    kind: str,
    *,
    mounting: Mounting,
    model: Path | None = None,
    verifier: Path | None = None,
    threads: int = 1,
    overrides: dict[str, str] | None = None,
) -> tuple[DetectFn, float]:
    """The detector as a function of a frame, and the decision threshold its card chose (the
    nn's verifier's, else its model's; hue: 0, it scores nothing)."""
    if kind == "hue":
        from swarmdock.services.hue.detector import HueDetector

        hue = HueDetector(hue_params(overrides or {}))

        def detect_hue(img: np.ndarray) -> list[RawBox]:
            d = hue.detect(img, mounting)
            return [] if d is None else [(*d.box_raw_px, d.score)]

        return detect_hue, 0.0
    if kind == "nn":
        from swarmdock.services.nn.detector import ModelError, OnnxDetector
        from swarmdock.services.nn.params import SHIPPED_MODEL

        nn_keys: dict[str, Callable[[str], Any]] = {
            "roi_mode": str,
            "horizon_margin_top": float,
            "verify": _flag,
        }
        unknown = set(overrides or {}) - set(nn_keys)
        if unknown:
            raise ToolError(f"--set {sorted(unknown)[0]}: the nn takes {', '.join(nn_keys)}")
        kwargs: dict[str, Any] = {}
        for k, v in (overrides or {}).items():
            try:
                kwargs[k] = nn_keys[k](v)
            except ValueError as exc:  # a bad number or flag
                raise ToolError(f"--set {k}: {exc}") from None
        second = verifier_in_effect(verifier, bool(kwargs.pop("verify", True)))
        try:
            net = OnnxDetector(
                model or SHIPPED_MODEL,
                threads=threads,
                score_threshold=0.05,
                verifier=second,
                **kwargs,
            )
        except ValueError as exc:  # ModelError: a bad roi_mode, a bad model
            raise ToolError(
                f"--set: {exc}" if not isinstance(exc, ModelError) else str(exc)
            ) from None
        if kwargs.get("roi_mode", net.roi_mode) != net.roi_mode:
            print(
                f"eval-detector: {net.path.name} has no roi_drop_max in its metadata (it was not "
                "trained on crops of varying height): the fixed ROI is used",
                file=sys.stderr,
            )

        def detect_nn(img: np.ndarray) -> list[RawBox]:
            return [(*d.box_raw_px, d.score) for d in net.detect_all(img, mounting)]

        return detect_nn, net.own_threshold
    raise ToolError(f"unknown detector {kind!r}: hue or nn")


def hue_params(overrides: dict[str, str]) -> HueParams:
    """The hue detector's parameters with ``--set`` overrides (strings, parsed by the model); a
    bad one is refused naming it."""
    from pydantic import ValidationError

    from swarmdock.services.hue.params import HueParams

    try:
        return HueParams(**overrides)  # type: ignore[arg-type]
    except ValidationError as exc:
        err = exc.errors()[0]
        # a check of the whole model (the scorer file) names no one field: the settings given
        key = ".".join(str(x) for x in err["loc"]) or ", ".join(sorted(overrides)) or "(defaults)"
        msg = err["msg"].removeprefix("Value error, ")
        raise ToolError(f"--set {key}: {msg}") from None


def add_mounting_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--mounting",
        choices=[m.value for m in Mounting],
        action="append",
        help="how the frames are mounted: once for every set or once per --dataset (default: "
        "what a generated set records, else cw90, the camera twin's)",
    )


def mounting_of(index: int, given: list[str], meta: dict[str, object]) -> Mounting:
    """The mounting of the ``index``-th ``--dataset``, whose ``swarmdock-dataset.json`` says
    ``meta`` (see :func:`add_mounting_option`)."""
    chosen = given[index] if len(given) > 1 else (given[0] if given else None)
    return Mounting(chosen or str(meta.get("mounting", "cw90")))


def _flag(value: str) -> bool:
    if value.lower() in ("1", "true", "yes", "on"):
        return True
    if value.lower() in ("0", "false", "no", "off"):
        return False
    raise ValueError(f"{value!r} is not true or false")


def verifier_in_effect(verifier: Path | None, verify: bool) -> Path | None:
    """The verifier the nn runs with: the one given, else the shipped one; none when off."""
    from swarmdock.services.nn.params import SHIPPED_VERIFIER

    return (verifier or SHIPPED_VERIFIER) if verify else None


@dataclass
class FrameResult:
    sample: Sample
    detections: list[RawBox]


def centre_hits(det: RawBox | tuple[float, ...], box: Box, *, margin: float = 0.25) -> bool:
    """The detection's centre on the box grown by ``margin`` of its size on each side (at
    least 3 px): a correct detection at the default."""
    gx = max(3.0, margin * (box.x_max - box.x_min))
    gy = max(3.0, margin * (box.y_max - box.y_min))
    cx, cy = (det[0] + det[2]) / 2, (det[1] + det[3]) / 2
    return box.x_min - gx <= cx <= box.x_max + gx and box.y_min - gy <= cy <= box.y_max + gy


DISTANCE_BANDS_M = ((0.0, 2.0), (2.0, 5.0), (5.0, 10.0), (10.0, float("inf")))
WIDTH_BANDS_PX = ((40.0, float("inf")), (15.0, 40.0), (6.0, 15.0), (0.0, 6.0))


def band_label(lo: float, hi: float, unit: str) -> str:
    return f"{lo:g}+ {unit}" if hi == float("inf") else f"{lo:g}-{hi:g} {unit}"


def band_metrics(results: list[FrameResult], *, decision_threshold: float) -> dict[str, Any]:
    """Success rate by the nearest annotated cap's distance (or width when distances are not
    recorded); only annotated non-empty frames count."""
    nonempty = [r for r in results if any(not b.difficult for b in r.sample.boxes)]
    by_distance = bool(nonempty) and all(
        b.distance_m is not None for r in nonempty for b in r.sample.boxes
    )
    out: dict[str, Any] = {"by": "distance_m" if by_distance else "width_px"}
    bands = DISTANCE_BANDS_M if by_distance else WIDTH_BANDS_PX
    for lo, hi in bands:
        label = band_label(lo, hi, "m" if by_distance else "px")
        chosen = []
        for r in nonempty:
            hard = [b for b in r.sample.boxes if not b.difficult]
            if by_distance:
                key = min(b.distance_m or 0.0 for b in hard)
            else:
                key = max(b.x_max - b.x_min for b in hard)
            if lo <= key < hi:
                chosen.append(r)
        m = frame_metrics(chosen, decision_threshold=decision_threshold, bands=False)
        out[label] = {"frames": m["annotated_nonempty"], "success_rate": m["success_rate"]}
    return out


#: what a frame's decision was, against its truth (``frame_outcome``)
OUTCOMES = (
    "correct",
    "missed",
    "wrong_location",
    "correct_empty",
    "false_positive",
    "difficult_only",
)


def frame_outcome(
    r: FrameResult, *, decision_threshold: float
) -> tuple[str, RawBox | None, Box | None]:
    """One frame's outcome (one of :data:`OUTCOMES`), its decision (the best detection at or
    above the threshold) and the annotated box that decision hit."""
    best = max(
        (d for d in r.detections if d[4] >= decision_threshold),
        key=lambda d: d[4],
        default=None,
    )
    hard = [b for b in r.sample.boxes if not b.difficult]
    if r.sample.boxes and not hard:
        return "difficult_only", best, None
    if not hard:
        return ("correct_empty" if best is None else "false_positive"), best, None
    # any annotated aMussel counts, the difficult ones included: the detector found one
    hit = next((b for b in r.sample.boxes if best is not None and centre_hits(best, b)), None)
    if best is None:
        return "missed", None, None
    if hit is None:
        return "wrong_location", best, None
    return "correct", best, hit


def _ci(successes: int, trials: int) -> list[float]:
    low, high = wilson(successes, trials)
    return [round(low, 4), round(high, 4)]


def frame_metrics(
    results: list[FrameResult], *, decision_threshold: float, bands: bool = True
) -> dict[str, Any]:
    """The paper's breakdown; a frame's decision is its best detection above the threshold.
    The rates carry their 95 % Wilson intervals (``*_95ci``)."""
    c = dict(
        frames=len(results),
        annotated_nonempty=0,
        annotated_empty=0,
        difficult_only=0,
        detected_nonempty=0,
        detected_empty=0,
        correct_empty=0,
        false_positive_frames=0,
        missed_frames=0,
        wrong_location_frames=0,
        correct_nonempty=0,
    )
    errors: list[float] = []
    for r in results:
        outcome, best, hit = frame_outcome(r, decision_threshold=decision_threshold)
        if outcome == "difficult_only":
            c["difficult_only"] += 1
            continue
        c["detected_nonempty" if best is not None else "detected_empty"] += 1
        if outcome in ("correct_empty", "false_positive"):
            c["annotated_empty"] += 1
            c["correct_empty" if best is None else "false_positive_frames"] += 1
            continue
        c["annotated_nonempty"] += 1
        if outcome == "missed":
            c["missed_frames"] += 1
        elif outcome == "wrong_location":
            c["missed_frames"] += 1
            c["wrong_location_frames"] += 1
        else:
            assert best is not None and hit is not None
            c["correct_nonempty"] += 1
            w, h = r.sample.width_px, r.sample.height_px
            dx = ((best[0] + best[2]) - (hit.x_min + hit.x_max)) / w  # normalised units (2/size)
            dy = ((best[1] + best[3]) - (hit.y_min + hit.y_max)) / h
            errors.append(float(np.hypot(dx, dy)))
    with_detection = c["detected_nonempty"]
    out: dict[str, Any] = dict(c)
    out["success_rate"] = (
        c["correct_nonempty"] / c["annotated_nonempty"] if c["annotated_nonempty"] else 0.0
    )
    out["success_rate_95ci"] = _ci(c["correct_nonempty"], c["annotated_nonempty"])
    out["recall"] = out["success_rate"]
    out["precision"] = c["correct_nonempty"] / with_detection if with_detection else 0.0
    out["false_positive_rate"] = (
        c["false_positive_frames"] / c["annotated_empty"] if c["annotated_empty"] else 0.0
    )
    out["false_positive_rate_95ci"] = _ci(c["false_positive_frames"], c["annotated_empty"])
    out["centre_error_norm"] = (
        {
            "mean": float(np.mean(errors)),
            "median": float(np.median(errors)),
            "p95": float(np.percentile(errors, 95)),
        }
        if errors
        else None
    )
    if bands:
        out["bands"] = band_metrics(results, decision_threshold=decision_threshold)
    return out


def coco_map(results: list[FrameResult]) -> tuple[float, float]:
    """(mAP@0.5, mAP@[.5:.95]) with pycocotools; difficult boxes are crowd (ignored) regions."""
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    images: list[dict[str, Any]] = []
    anns: list[dict[str, Any]] = []
    dets: list[dict[str, Any]] = []
    for i, r in enumerate(results):
        images.append({"id": i, "width": r.sample.width_px, "height": r.sample.height_px})
        for b in r.sample.boxes:
            w, h = b.x_max - b.x_min, b.y_max - b.y_min
            anns.append(
                {
                    "id": len(anns) + 1,
                    "image_id": i,
                    "category_id": 1,
                    "bbox": [b.x_min, b.y_min, w, h],
                    "area": w * h,
                    "iscrowd": 1 if b.difficult else 0,
                }
            )
        for d in r.detections:
            dets.append(
                {
                    "image_id": i,
                    "category_id": 1,
                    "score": d[4],
                    "bbox": [d[0], d[1], d[2] - d[0], d[3] - d[1]],
                }
            )
    if not any(a["iscrowd"] == 0 for a in anns):
        return 0.0, 0.0
    gt = COCO()
    gt.dataset = {
        "images": images,
        "annotations": anns,
        "categories": [{"id": 1, "name": "amussel"}],
    }
    with contextlib.redirect_stdout(io.StringIO()):
        gt.createIndex()
        if not dets:
            return 0.0, 0.0
        dt = gt.loadRes(dets)
        ev = COCOeval(gt, dt, "bbox")
        ev.params.areaRng = [[0, 1e10]] * 4  # one class of small objects: no area split
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
    return max(0.0, float(ev.stats[1])), max(0.0, float(ev.stats[0]))


def ap_matches(
    r: FrameResult, *, iou_min: float = 0.5, max_dets: int = 100
) -> tuple[int, list[tuple[float, int]]]:
    """One frame's detections matched to its truth as ``COCOeval`` matches them at one IoU
    (best first; each to the unmatched box it overlaps most, difficult boxes as crowd regions
    whose detections are ignored): the frame's count of boxes that count, and (score, 1 for a
    true positive or 0) per detection that counts. :func:`stats.average_precision` of every
    frame's matches is ``coco_map``'s mAP@0.5; ``eval-compare`` resamples frames with them."""
    from pycocotools import mask as coco_mask

    gts = sorted(r.sample.boxes, key=lambda b: b.difficult)  # the boxes that count first
    dets = sorted(r.detections, key=lambda d: -d[4])[:max_dets]
    counted = sum(not b.difficult for b in gts)
    if not gts:
        return 0, [(float(d[4]), 0) for d in dets]
    if not dets:
        return counted, []
    # COCO's own overlaps: over the union, or over the detection's area for a crowd box
    ious = coco_mask.iou(
        np.asarray([[d[0], d[1], d[2] - d[0], d[3] - d[1]] for d in dets], np.float64),
        np.asarray([[b.x_min, b.y_min, b.x_max - b.x_min, b.y_max - b.y_min] for b in gts]),
        [int(b.difficult) for b in gts],
    )
    matched = [False] * len(gts)
    out: list[tuple[float, int]] = []
    for di, d in enumerate(dets):
        best, m = min(iou_min, 1 - 1e-10), -1
        for g, b in enumerate(gts):
            if matched[g] and not b.difficult:
                continue
            if m > -1 and not gts[m].difficult and b.difficult:
                break  # matched a box that counts: no crowd region after it
            if ious[di, g] < best:
                continue
            best, m = float(ious[di, g]), g
        if m == -1:
            out.append((float(d[4]), 0))
        elif not gts[m].difficult:
            matched[m] = True
            out.append((float(d[4]), 1))
    return counted, out


def evaluate(
    dataset: Path,
    detect: DetectFn,
    *,
    decision_threshold: float,
    progress: bool = True,
    limit: int | None = None,
) -> dict[str, Any]:
    samples = read(dataset)[:limit]
    if not samples:
        raise ToolError(f"{dataset}: no annotated images")
    results: list[FrameResult] = []
    busy_s = 0.0
    with Progress(disable=not progress, transient=True, console=Console(stderr=True)) as bar:
        task = bar.add_task("evaluating", total=len(samples))
        for s in samples:
            img = cv2.imread(str(s.image_path))
            if img is None:
                raise ToolError(f"{s.image_path}: cannot read image")
            t0 = time.perf_counter()
            dets = detect(img)
            busy_s += time.perf_counter() - t0
            results.append(FrameResult(s, dets))
            bar.advance(task)
    out = frame_metrics(results, decision_threshold=decision_threshold)
    out["map50"], out["map50_95"] = coco_map(results)
    matches = [ap_matches(r) for r in results]
    # how far the frames alone move it: the bootstrap over them (1000 draws, seeded)
    low, high = ap_interval(matches)
    out["map50_95ci"] = [round(low, 4), round(high, 4)]
    out["fps"] = len(samples) / busy_s if busy_s > 0 else 0.0
    out["dataset"] = str(dataset)
    # each frame's outcome by its image's path in the set: what `eval-compare` pairs
    out["frame_outcomes"] = {
        _image_key(dataset, r.sample): frame_outcome(r, decision_threshold=decision_threshold)[0]
        for r in results
    }
    # and each frame's detections matched at IoU 0.5: [boxes that count, [[score, tp], ...]]
    out["frame_matches"] = {
        _image_key(dataset, r.sample): [n, [[round(sc, 6), tp] for sc, tp in found]]
        for r, (n, found) in zip(results, matches, strict=True)
    }
    return out


def _image_key(dataset: Path, s: Sample) -> str:
    try:
        return s.image_path.relative_to(dataset).as_posix()
    except ValueError:  # a set whose list names images elsewhere
        return s.image_path.as_posix()


_ROWS = (
    "frames",
    "annotated_nonempty",
    "annotated_empty",
    "difficult_only",
    "false_positive_frames",
    "missed_frames",
    "wrong_location_frames",
    "correct_nonempty",
)
_RATES = ("success_rate", "false_positive_rate", "precision", "map50", "map50_95")


def _print_table(name: str, results: list[dict[str, Any]]) -> None:
    t = Table(title=f"{name} detector")
    t.add_column("metric")
    for r in results:
        name = Path(r["dataset"]).name or r["dataset"]
        t.add_column(f"{name}\n{r['domain']}\n{r['source']}, {r['mounting']}", justify="right")
    for key in _ROWS:
        t.add_row(key, *(str(r[key]) for r in results))
    for key in _RATES:
        cells = []
        for r in results:
            ci = r.get(f"{key}_95ci")
            cells.append(f"{r[key]:.4f}" + (f" ({ci[0]:.2f}-{ci[1]:.2f})" if ci else ""))
        t.add_row(key + (" (95 % interval)" if f"{key}_95ci" in results[0] else ""), *cells)
    labels = [k for k in results[0]["bands"] if k != "by"]
    for r in results[1:]:
        labels += [k for k in r["bands"] if k != "by" and k not in labels]
    for label in labels:
        cells = []
        for r in results:
            b = r["bands"].get(label)
            cells.append(
                "" if b is None or not b["frames"] else f"{b['success_rate']:.3f} ({b['frames']})"
            )
        t.add_row(f"success, nearest cap {label}", *cells)
    cells = []
    for r in results:
        e = r["centre_error_norm"]
        cells.append("" if not e else f"{e['mean']:.4f} / {e['median']:.4f} / {e['p95']:.4f}")
    t.add_row("centre error (norm) mean / median / p95", *cells)
    t.add_row("fps (detector only)", *(f"{r['fps']:.1f}" for r in results))
    Console(width=max(100, 44 + 20 * len(results))).print(t)


def key_values(pairs: list[str]) -> dict[str, str]:
    """``--set KEY=VALUE`` options as a dict (the value still a string: the model parses it)."""
    out = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise ToolError(f"--set {pair!r}: expected KEY=VALUE")
        out[key.strip()] = value.strip()
    return out


def entry(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="swarmdock eval-detector",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--detector", choices=["hue", "nn"], required=True)
    parser.add_argument(
        "--dataset",
        type=Path,
        required=True,
        action="append",
        help="VOC or YOLO dataset folder (repeat to compare sets side by side)",
    )
    parser.add_argument("--model", type=Path, help="ONNX model (nn; default: the shipped one)")
    parser.add_argument(
        "--verifier",
        type=Path,
        help="the nn's second look at its boxes, an ONNX verifier (default: the shipped one; "
        "--set verify=false for the detector alone)",
    )
    parser.add_argument("--threads", type=int, default=1, help="onnxruntime threads (nn)")
    parser.add_argument(
        "--threshold",
        type=float,
        help="score above which the nn's best box counts as a frame's detection (default: the "
        "verifier's own score_threshold, without one the model's, else 0.35)",
    )
    add_mounting_option(parser)
    parser.add_argument(
        "--set",
        dest="settings",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a detector parameter, repeatable: hue (e.g. roi_mode=fixed, geometry=horizon) or "
        "nn (roi_mode=horizon|fixed, horizon_margin_top, verify=true|false)",
    )
    parser.add_argument("--limit", type=int, help="evaluate only the first N images of each set")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    mountings = args.mounting or []
    if len(mountings) not in (0, 1, len(args.dataset)):
        parser.error("give --mounting once, or once per --dataset")
    if args.limit is not None and args.limit < 1:
        parser.error("--limit must be at least 1")
    if args.threshold is not None and not 0.0 <= args.threshold <= 1.0:  # nan too
        parser.error(f"--threshold {args.threshold}: a score, from 0 to 1")
    results = []
    try:
        overrides = key_values(args.settings)
        #: one per mounting (a model loads once), each with its card's threshold
        detectors: dict[Mounting, tuple[DetectFn, float]] = {}
        for k, path in enumerate(args.dataset):
            meta = read_info(path)
            mounting = mounting_of(k, mountings, meta)
            if mounting not in detectors:
                detectors[mounting] = make_detector(
                    args.detector,
                    mounting=mounting,
                    model=args.model,
                    verifier=args.verifier,
                    threads=args.threads,
                    overrides=overrides,
                )
            detect, own = detectors[mounting]
            threshold = args.threshold if args.threshold is not None else own
            result = evaluate(
                path,
                detect,
                decision_threshold=threshold,
                progress=not args.json,
                limit=args.limit,
            )
            # a set of ours is in-domain unless its renderer is one no detector trains on
            own = bool(meta) and meta.get("source") not in EVALUATION_ONLY
            result["domain"] = "in-domain" if own else "cross-domain"
            result["source"] = str(meta.get("source", "other"))
            result["mounting"] = mounting.value
            result["detector"] = args.detector
            result["decision_threshold"] = threshold
            results.append(result)
    except (SwarmdockError, ValueError, OSError) as exc:
        print(f"swarmdock eval-detector: {exc}", file=sys.stderr)
        return 2
    if args.json:
        doc = results[0] if len(results) == 1 else {"detector": args.detector, "datasets": results}
        print(json.dumps(doc))
    else:
        _print_table(args.detector, results)
    return 0
