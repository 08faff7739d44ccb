"""``swarmdock eval-tracking``: the whole perception chain on labelled stills of any camera.

``eval-detector`` scores each detector frame by frame; what docking steers by is the fused
track, which needs a target seen over several frames. Recordings with a per-frame truth are
rare; labelled stills of another camera are not. This tool makes a short sequence of each still
(VOC or YOLO, as ``eval-detector`` reads them) and runs both detectors and the fusion on it as
``swarmdock replay`` does: the services' own cores, every frame in lockstep, the network with
its persistence, the filter in calm water (``--condition``).

The sequence is the still seen by a camera that moves as a mast on waves moves it (seeded per
still): the image bobs and sways (a few pixels, 0.2-0.6 Hz), rolls (up to a few degrees) and
jitters, with fresh sensor noise in every frame and, by default, each frame JPEG-encoded as a
recording is. The scene itself stands still: no cap drifts, no wave moves across it. So a
still's sequence tests what the chain makes of that scene over time (a false alarm that the
network repeats in every frame, a cap one detector misses), not the target's own motion, and
the fused track's accuracy against the detectors' is not a figure here (their errors are the
same in every frame); ``swarmdock replay`` on a recording gives that.

Per still (a sequence of ``--frames`` frames at ``--fps``), by what it shows:

* an *empty* still (no box): the frames where the fused track is valid (issue 12's target: 0
  valid track cycles with no cap in view), and the frames each detector claimed a cap;
* a still *with a cap* (a box not marked difficult): whether the track became valid on a cap
  (its position within a box grown by 25 %, at least 3 px, as ``eval-detector`` scores a
  detection), after how many seconds, and its valid frames elsewhere (a track on something
  else); each detector's share of the frames it found a cap in;
* a still whose only boxes are *difficult*: counted apart, as ``eval-detector`` does.

Over the set: the share of empty stills with any valid track frame, and of stills with a cap
whose track was valid on it (each with its 95 % Wilson interval: the still is the independent
unit, not its frames), the time to acquire, by the cap's width band. Exit 0 evaluated, 2 a bad
argument or a set it cannot read.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from rich.console import Console
from rich.progress import Progress
from rich.table import Table

from swarmdock.edge.mounting import to_raw, upright
from swarmdock.schemas import imaging
from swarmdock.schemas.errors import SwarmdockError
from swarmdock.schemas.messages import Mounting, WaterCondition
from swarmdock.services.nn.params import SHIPPED_MODEL, SHIPPED_VERIFIER
from swarmdock.tools.dataset import EVALUATION_ONLY, Box, Sample, read
from swarmdock.tools.dataset import info as read_info
from swarmdock.tools.errors import ToolError
from swarmdock.tools.evaluate import (
    DISTANCE_BANDS_M,
    WIDTH_BANDS_PX,
    add_mounting_option,
    band_label,
    centre_hits,
    mounting_of,
)
from swarmdock.tools.replay import ReplayDetectors, replay_frames
from swarmdock.tools.stats import rate


@dataclass(frozen=True)
class Shake:
    """How the camera moves over one sequence (upright pixels and degrees; sinusoids as a mast
    on waves moves, plus a small per-frame jitter)."""

    sway_px: float
    bob_px: float
    roll_deg: float
    sway_hz: float
    bob_hz: float
    roll_hz: float
    phases_rad: tuple[float, float, float]
    jitter_px: float

    @classmethod
    def random(cls, rng: np.random.Generator) -> Shake:
        return cls(
            sway_px=float(rng.uniform(1.0, 5.0)),
            bob_px=float(rng.uniform(2.0, 8.0)),
            roll_deg=float(rng.uniform(0.3, 2.5)),
            sway_hz=float(rng.uniform(0.2, 0.6)),
            bob_hz=float(rng.uniform(0.2, 0.6)),
            roll_hz=float(rng.uniform(0.2, 0.6)),
            phases_rad=tuple(float(p) for p in rng.uniform(0, 2 * math.pi, 3)),  # type: ignore[arg-type]
            jitter_px=0.4,
        )

    def affine(
        self, t_s: float, jitter: tuple[float, float], up_size: tuple[int, int]
    ) -> np.ndarray:
        """The 2x3 map from the still's upright pixels to the frame's at time ``t_s``."""
        w, h = up_size
        p = self.phases_rad
        dx = self.sway_px * math.sin(2 * math.pi * self.sway_hz * t_s + p[0]) + jitter[0]
        dy = self.bob_px * math.sin(2 * math.pi * self.bob_hz * t_s + p[1]) + jitter[1]
        roll = self.roll_deg * math.sin(2 * math.pi * self.roll_hz * t_s + p[2])
        a = np.asarray(cv2.getRotationMatrix2D((w / 2, h / 2), roll, 1.0), np.float64)
        a[0, 2] += dx
        a[1, 2] += dy
        return a


def moved_box(box: Box, a: np.ndarray, raw_size: tuple[int, int], mounting: Mounting) -> Box:
    """A still's raw-pixel box where frame ``a`` (upright) puts it: the bounds of its corners
    moved (an affine map moves a box's centre to the centre of its moved corners)."""
    w, h = raw_size
    x0, y0, x1, y1 = imaging.raw_box_to_upright_px(
        (box.x_min, box.y_min, box.x_max, box.y_max), w, h, mounting
    )
    # OpenCV's warp maps pixel centres, which sit at k + 0.5 in the boxes' continuous pixels
    corners = np.array([[x0, y0, 1], [x1, y0, 1], [x0, y1, 1], [x1, y1, 1]], np.float64)
    corners[:, :2] -= 0.5
    moved = corners @ a.T + 0.5
    ux0, uy0 = moved.min(axis=0)
    ux1, uy1 = moved.max(axis=0)
    rx0, ry0, rx1, ry1 = imaging.upright_box_to_raw_px(
        (float(ux0), float(uy0), float(ux1), float(uy1)), w, h, mounting
    )
    return Box(rx0, ry0, rx1, ry1, difficult=box.difficult, distance_m=box.distance_m)


def sequence(
    still_raw: np.ndarray,
    boxes: list[Box],
    mounting: Mounting,
    *,
    frames: int,
    fps: float,
    rng: np.random.Generator,
    noise_std: float = 2.0,
    jpeg_quality: int | None = 90,
) -> Iterator[tuple[np.ndarray, list[Box]]]:
    """The still's frames (raw, in its mounting) and its boxes in each, as a camera moving by a
    seeded :class:`Shake` records them."""
    shake = Shake.random(rng)
    up = upright(still_raw, mounting)
    uh, uw = up.shape[:2]
    raw_size = (still_raw.shape[1], still_raw.shape[0])
    for k in range(frames):
        jitter = (float(rng.normal(0, shake.jitter_px)), float(rng.normal(0, shake.jitter_px)))
        a = shake.affine(k / fps, jitter, (uw, uh))
        # the edges the motion uncovers repeat the still's border (a reflection could mirror a
        # cap near the edge into view)
        frame = cv2.warpAffine(
            up, a, (uw, uh), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
        )
        if noise_std > 0:
            noise = rng.normal(0, noise_std, frame.shape)
            frame = np.clip(frame.astype(np.float64) + noise, 0, 255).astype(np.uint8)
        if jpeg_quality is not None:
            ok, buf = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality])
            if not ok:  # pragma: no cover - OpenCV encodes any 8-bit image
                raise ToolError("OpenCV could not encode a frame as JPEG")
            frame = np.asarray(cv2.imdecode(buf, cv2.IMREAD_COLOR), np.uint8)
        yield (
            np.ascontiguousarray(to_raw(frame, mounting)),
            [moved_box(b, a, raw_size, mounting) for b in boxes],
        )


def _raw_point(
    ex: float, ey: float, raw_size: tuple[int, int], mounting: Mounting
) -> tuple[float, ...]:
    """A normalised world-upright position as a degenerate raw-pixel box (``centre_hits``'s)."""
    w, h = raw_size
    uw, uh = imaging.upright_size(w, h, mounting)
    x, y = imaging.norm_to_upright_px(ex, ey, uw, uh)
    u, v = imaging.upright_px_to_raw(x, y, w, h, mounting)
    return (u, v, u, v)


def _on_a_cap(
    pos: dict[str, Any] | None, boxes: list[Box], raw_size: tuple[int, int], mounting: Mounting
) -> bool:
    if pos is None:
        return False
    point = _raw_point(pos["ex"], pos["ey"], raw_size, mounting)
    return any(centre_hits(point, b) for b in boxes)


class SequenceWriter:
    """A still's sequence as ``swarmdock replay`` reads a recording: ``approach.avi`` (MJPG,
    the frames as the chain saw them, in the still's mounting) and ``truth.csv``
    (``frame_index, visible, ex, ey``: the nearest cap not marked difficult, the widest in the
    upright image; ``visible`` 0 where there is none)."""

    def __init__(
        self, out: Path, fps: float, raw_size: tuple[int, int], mounting: Mounting
    ) -> None:
        out.mkdir(parents=True, exist_ok=True)
        self.video = out / "approach.avi"
        self.truth = out / "truth.csv"
        self._raw_size, self._mounting = raw_size, mounting
        self._writer = cv2.VideoWriter(
            str(self.video), cv2.VideoWriter.fourcc(*"MJPG"), fps, raw_size
        )
        if not self._writer.isOpened():
            raise ToolError(f"{self.video}: OpenCV cannot write an MJPG video there")
        self._rows = ["frame_index,visible,ex,ey"]

    def add(self, frame: np.ndarray, boxes: list[Box]) -> None:
        self._writer.write(frame)
        hard = [b for b in boxes if not b.difficult]
        k = len(self._rows) - 1
        if not hard:
            self._rows.append(f"{k},0,,")
            return
        w, h = self._raw_size
        b = max(hard, key=lambda b: _upright_width(b, self._raw_size, self._mounting))
        x0, y0, x1, y1 = imaging.raw_box_to_norm(
            (b.x_min, b.y_min, b.x_max, b.y_max), w, h, self._mounting
        )
        self._rows.append(f"{k},1,{(x0 + x1) / 2:.6f},{(y0 + y1) / 2:.6f}")

    def close(self) -> None:
        self._writer.release()
        self.truth.write_text("\n".join(self._rows) + "\n")


def kind_of(sample: Sample) -> str:
    """``empty``, ``cap`` (a box not marked difficult) or ``difficult_only``."""
    if not sample.boxes:
        return "empty"
    return "cap" if any(not b.difficult for b in sample.boxes) else "difficult_only"


@dataclass(frozen=True)
class Sequences:
    """How each still becomes a sequence, and how the filter takes it (the CLI's options)."""

    frames: int = 30
    fps: float = 10.0
    seed: int = 0
    condition: WaterCondition = WaterCondition.CALM
    jpeg_quality: int | None = 90
    noise_std: float = 2.0


def score_still(
    sample: Sample,
    detectors: ReplayDetectors,
    mounting: Mounting,
    spec: Sequences,
    seed: int,
    video_dir: Path | None = None,
) -> dict[str, Any]:
    """One still's sequence (its camera's motion seeded by ``seed``) through the chain, and
    what it made of it; with ``video_dir``, the sequence also written there for ``swarmdock
    replay`` (:class:`SequenceWriter`)."""
    fps = spec.fps
    img = cv2.imread(str(sample.image_path))
    if img is None:
        raise ToolError(f"{sample.image_path}: cannot read image")
    raw_size = (img.shape[1], img.shape[0])
    boxes_at: list[list[Box]] = []

    writer = (
        SequenceWriter(video_dir / sample.image_path.stem, fps, raw_size, mounting)
        if video_dir is not None
        else None
    )

    def images() -> Iterator[np.ndarray]:
        rng = np.random.default_rng(seed)
        for frame, boxes in sequence(
            img,
            sample.boxes,
            mounting,
            frames=spec.frames,
            fps=fps,
            rng=rng,
            noise_std=spec.noise_std,
            jpeg_quality=spec.jpeg_quality,
        ):
            boxes_at.append(boxes)
            if writer is not None:
                writer.add(frame, boxes)
            yield frame

    try:
        entries, _counts = replay_frames(
            images(), fps, mounting=mounting, detectors=detectors.fresh(), condition=spec.condition
        )
    finally:
        if writer is not None:
            writer.close()
    kind = kind_of(sample)
    out: dict[str, Any] = {"image": sample.image_path.name, "kind": kind, "frames": len(entries)}
    valid = [e for e in entries if e["track_valid"]]
    out["valid_frames"] = len(valid)
    for source in ("hue", "nn"):
        out[f"{source}_frames"] = sum(1 for e in entries if e[source] is not None)
    if kind != "cap":
        return out
    on_cap = [e["frame"] for e in valid if _on_a_cap(e, boxes_at[e["frame"]], raw_size, mounting)]
    out["valid_on_cap"] = len(on_cap)
    out["valid_elsewhere"] = len(valid) - len(on_cap)
    out["acquire_s"] = round(on_cap[0] / fps, 3) if on_cap else None
    for source in ("hue", "nn"):
        out[f"{source}_on_cap"] = sum(
            1 for e in entries if _on_a_cap(e[source], boxes_at[e["frame"]], raw_size, mounting)
        )
    hard = [b for b in sample.boxes if not b.difficult]
    # the nearest cap's width in the upright image, and its distance where the set records it
    out["width_px"] = round(max(_upright_width(b, raw_size, mounting) for b in hard), 1)
    distances = [b.distance_m for b in hard if b.distance_m is not None]
    out["distance_m"] = min(distances) if len(distances) == len(hard) else None
    return out


def _upright_width(box: Box, raw_size: tuple[int, int], mounting: Mounting) -> float:
    x0, _y0, x1, _y1 = imaging.raw_box_to_upright_px(
        (box.x_min, box.y_min, box.x_max, box.y_max), raw_size[0], raw_size[1], mounting
    )
    return x1 - x0


def _band(value: float, by_distance: bool) -> str:
    """The still's band, as ``eval-detector`` labels them (by distance, else by width)."""
    unit, bands = ("m", DISTANCE_BANDS_M) if by_distance else ("px", WIDTH_BANDS_PX)
    return next((band_label(lo, hi, unit) for lo, hi in bands if lo <= value < hi), "other")


def summarise(stills: list[dict[str, Any]], *, fps: float, within_s: float) -> dict[str, Any]:
    """The set's figures from its stills' (see the module doc)."""
    empty = [s for s in stills if s["kind"] == "empty"]
    caps = [s for s in stills if s["kind"] == "cap"]
    acquired = [s for s in caps if s["acquire_s"] is not None]
    times = [s["acquire_s"] for s in acquired]
    by_distance = bool(caps) and all(s["distance_m"] is not None for s in caps)
    bands: dict[str, dict[str, Any]] = {}
    for s in caps:
        key = s["distance_m"] if by_distance else s["width_px"]
        b = bands.setdefault(_band(key, by_distance), {"stills": 0, "acquired": 0})
        b["stills"] += 1
        b["acquired"] += s["acquire_s"] is not None
    frames = sum(s["frames"] for s in caps)
    return {
        "stills": len(stills),
        "empty_stills": len(empty),
        "cap_stills": len(caps),
        "difficult_only_stills": sum(1 for s in stills if s["kind"] == "difficult_only"),
        # issue 12: no valid track while no cap is in view
        "empty_with_valid_track": rate(sum(1 for s in empty if s["valid_frames"]), len(empty)),
        "valid_frames_while_empty": sum(s["valid_frames"] for s in empty),
        "empty_frames": sum(s["frames"] for s in empty),
        "empty_claimed": {
            src: sum(1 for s in empty if s[f"{src}_frames"]) for src in ("hue", "nn")
        },
        "acquired": rate(len(acquired), len(caps)),
        "acquired_within": {
            "s": within_s,
            **rate(sum(1 for t in times if t <= within_s), len(caps)),
        },
        "acquire_s_median": statistics.median(times) if times else None,
        "track_elsewhere_stills": sum(1 for s in caps if s["valid_elsewhere"]),
        "found_share": {
            src: (sum(s[f"{src}_on_cap"] for s in caps) / frames) if frames else None
            for src in ("hue", "nn")
        },
        "bands": {"by": "distance_m" if by_distance else "width_px", **bands},
        "fps": fps,
    }


def evaluate_set(
    dataset: Path,
    detectors: ReplayDetectors,
    mounting: Mounting,
    spec: Sequences,
    *,
    within_s: float,
    limit: int | None,
    progress: bool,
    video_dir: Path | None = None,
) -> dict[str, Any]:
    samples = read(dataset)[:limit]
    if not samples:
        raise ToolError(f"{dataset}: no annotated images")
    stills = []
    with Progress(disable=not progress, transient=True, console=Console(stderr=True)) as bar:
        task = bar.add_task(f"sequences of {dataset.name}", total=len(samples))
        for k, sample in enumerate(samples):
            stills.append(
                score_still(
                    sample,
                    detectors,
                    mounting,
                    spec,
                    spec.seed * 100_003 + k,  # each still its own camera motion
                    video_dir,
                )
            )
            bar.advance(task)
    meta = read_info(dataset)
    own = bool(meta) and meta.get("source") not in EVALUATION_ONLY
    return {
        "dataset": str(dataset),
        "domain": "in-domain" if own else "cross-domain",
        "source": str(meta.get("source", "other")),
        "mounting": mounting.value,
        **summarise(stills, fps=spec.fps, within_s=within_s),
        "per_still": stills,
    }


def _pct(r: dict[str, Any]) -> str:
    if not r["of"]:
        return "-"
    lo, hi = r["rate_95ci"]
    return f"{r['count']}/{r['of']} ({100 * r['rate']:.1f} %, {100 * lo:.0f}-{100 * hi:.0f})"


def print_results(results: list[dict[str, Any]]) -> None:
    console = Console()
    table = Table(title="the fused track on sequences made from stills (eval-tracking)")
    table.add_column("")
    for r in results:
        table.add_column(f"{Path(r['dataset']).name}\n{r['domain']}, {r['mounting']}")
    rows: list[tuple[str, Callable[[dict[str, Any]], str]]] = [
        (
            "stills (empty / with a cap / difficult only)",
            lambda r: f"{r['empty_stills']} / {r['cap_stills']} / {r['difficult_only_stills']}",
        ),
        ("empty stills with a valid track (95 % CI)", lambda r: _pct(r["empty_with_valid_track"])),
        (
            "valid frames while empty",
            lambda r: f"{r['valid_frames_while_empty']} of {r['empty_frames']}",
        ),
        (
            "empty stills hue / nn claimed a cap in",
            lambda r: f"{r['empty_claimed']['hue']} / {r['empty_claimed']['nn']}",
        ),
        ("stills whose track was valid on the cap", lambda r: _pct(r["acquired"])),
        (
            "... within the time",
            lambda r: f"{_pct(r['acquired_within'])} in {r['acquired_within']['s']:g} s",
        ),
        (
            "median time to acquire (s)",
            lambda r: "-" if r["acquire_s_median"] is None else f"{r['acquire_s_median']:.2f}",
        ),
        ("stills with a valid track elsewhere", lambda r: str(r["track_elsewhere_stills"])),
        (
            "acquired by the cap's band",
            lambda r: "; ".join(
                f"{k} {v['acquired']}/{v['stills']}" for k, v in r["bands"].items() if k != "by"
            ),
        ),
        (
            "frames with the cap found, hue / nn",
            lambda r: " / ".join(
                "-" if v is None else f"{100 * v:.1f} %" for v in r["found_share"].values()
            ),
        ),
    ]
    for name, cell in rows:
        table.add_row(name, *(cell(r) for r in results))
    console.print(table)


def entry(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="swarmdock eval-tracking",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--dataset",
        type=Path,
        required=True,
        action="append",
        help="VOC or YOLO dataset folder (repeat for several sets side by side)",
    )
    add_mounting_option(parser)
    parser.add_argument(
        "--frames", type=int, default=30, help="frames in each still's sequence (30)"
    )
    parser.add_argument("--fps", type=float, default=10.0, help="the sequence's frame rate (10)")
    parser.add_argument("--seed", type=int, default=0, help="seeds every still's camera motion (0)")
    parser.add_argument(
        "--condition",
        choices=[c.value for c in WaterCondition],
        default=WaterCondition.CALM.value,
        help="the filter's water condition: how many frames in a row make a track (calm)",
    )
    parser.add_argument(
        "--within-s",
        type=float,
        default=2.0,
        help="the time to acquire counted apart (issue 12's 2 s)",
    )
    parser.add_argument(
        "--noise-std",
        type=float,
        default=2.0,
        help="sensor noise added to each frame (2 grey levels)",
    )
    parser.add_argument(
        "--jpeg-quality",
        type=int,
        default=90,
        help="each frame JPEG-encoded at this quality, as a recording (90; 0: not encoded)",
    )
    parser.add_argument("--model", type=Path, help="ONNX model (default: the shipped one)")
    parser.add_argument(
        "--no-verifier", action="store_true", help="the network without its second look"
    )
    parser.add_argument("--limit", type=int, help="only the first N stills of each set")
    parser.add_argument(
        "--videos",
        type=Path,
        metavar="DIR",
        help="also write each still's sequence there (DIR/<set>/<still>/approach.avi and "
        "truth.csv), for `swarmdock replay --truth ... --rrd ...` to step through",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    mountings = args.mounting or []
    if len(mountings) not in (0, 1, len(args.dataset)):
        parser.error("give --mounting once, or once per --dataset")
    if args.frames < 2:
        parser.error("--frames must be at least 2")
    if not args.fps > 0 or not math.isfinite(args.fps):
        parser.error("--fps must be a positive number")
    if not 0 <= args.jpeg_quality <= 100:
        parser.error("--jpeg-quality: 1-100, or 0 for none")
    if not args.noise_std >= 0:
        parser.error("--noise-std must be 0 or more")
    if args.limit is not None and args.limit < 1:
        parser.error("--limit must be at least 1")
    results = []
    try:
        detectors = ReplayDetectors(
            model=args.model or SHIPPED_MODEL,
            verifier=None if args.no_verifier else SHIPPED_VERIFIER,
        )
        spec = Sequences(
            frames=args.frames,
            fps=args.fps,
            seed=args.seed,
            condition=WaterCondition(args.condition),
            jpeg_quality=args.jpeg_quality or None,
            noise_std=args.noise_std,
        )
        for k, path in enumerate(args.dataset):
            mounting = mounting_of(k, mountings, read_info(path))
            results.append(
                evaluate_set(
                    path,
                    detectors,
                    mounting,
                    spec,
                    within_s=args.within_s,
                    limit=args.limit,
                    progress=not args.json,
                    video_dir=args.videos / path.name if args.videos else None,
                )
            )
    except (SwarmdockError, ValueError, OSError) as exc:
        print(f"swarmdock eval-tracking: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(results[0] if len(results) == 1 else {"datasets": results}))
    else:
        print_results(results)
    return 0
