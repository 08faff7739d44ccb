"""``swarmdock bench fusion DIR [DIR ...]``: the fused track against the best single detector on
recorded approaches (issue 12: "fused RMSE of ex <= 0.8x the best single detector on the same
frames"), as recorded and with each detector's detections jittered.

Each DIR is an approach as ``swarmdock dataset --video`` writes it: ``approach.avi`` and
``truth.csv``, with ``imu.csv`` and ``vehicle.toml`` used when they are there (as ``swarmdock
replay --imu --config`` uses them). The detectors run once per video; the fusion then runs on
their detections as they came, and again with seeded white noise of each ``--jitter`` std
(normalised units, on ex and ey of every detection, each ``--seeds`` seed a draw) added to both
detectors', each time with every source's measured scatter weighing its variance (the fusion's
default) and without (``filter.scatter_window=0``, the fusion before stop 36). A draw depends
on its seed, the jitter and the directory's place in the list: the same command prints the
same figures.

Why the jitter: our renderers' detectors land within ~0.6 px of the truth (an RMSE of ex of
~0.002), which leaves a filter nothing to smooth; a real camera's detectors jitter by pixels.
These are our renderers' frames (the lake camera's are in-domain for the network, the harbour
camera's are not), and the jitter is white, which a real detector's error need not be.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.progress import Progress
from rich.table import Table

from swarmdock.schemas import messages as m
from swarmdock.services.fusion.config import FusionSettings
from swarmdock.tools.errors import ToolError
from swarmdock.tools.replay import (
    figures,
    fusion_settings,
    read_imu,
    read_truth,
    refuse,
    replay,
)

#: the issue's bound on fused / best detector
TARGET_RATIO = 0.8


def jittered(
    detections: list[dict[str, m.Detection]], std: float, rng: np.random.Generator
) -> list[dict[str, m.Detection]]:
    """Every found detection moved by white noise of ``std`` on ex and ey (box with it), kept
    inside the image."""
    if std <= 0:
        return detections
    out = []
    for dets in detections:
        moved = {}
        for name, d in dets.items():
            if not d.detected or d.ex_norm is None or d.ey_norm is None:
                moved[name] = d
                continue
            dx, dy = (float(v) for v in rng.normal(0.0, std, 2))
            update: dict[str, Any] = {
                "ex_norm": float(np.clip(d.ex_norm + dx, -1.0, 1.0)),
                "ey_norm": float(np.clip(d.ey_norm + dy, -1.0, 1.0)),
            }
            if d.box is not None:
                b = d.box
                update["box"] = m.BoxNorm(
                    x_min=float(np.clip(b.x_min + dx, -1.0, 1.0)),
                    y_min=float(np.clip(b.y_min + dy, -1.0, 1.0)),
                    x_max=float(np.clip(b.x_max + dx, -1.0, 1.0)),
                    y_max=float(np.clip(b.y_max + dy, -1.0, 1.0)),
                )
            moved[name] = d.model_copy(update=update)
        out.append(moved)
    return out


def run(
    directories: list[Path],
    *,
    jitters: list[float],
    seeds: list[int],
    mounting: m.Mounting = m.Mounting.UPRIGHT,
    progress: bool = True,
) -> dict[str, Any]:
    """Per video, per jitter: fused / best detector with the measured scatter and without it
    (each seed's, and their median), and per jitter the median over the videos."""
    videos: list[dict[str, Any]] = []
    with Progress(disable=not progress, transient=True) as bar:
        task = bar.add_task("fusion on recordings", total=len(directories))
        for vi, d in enumerate(directories):
            video, truth_csv = d / "approach.avi", d / "truth.csv"
            if not video.exists() or not truth_csv.exists():
                raise ToolError(
                    f"{d}: needs approach.avi and truth.csv (swarmdock dataset --video)"
                )
            truth = read_truth(truth_csv)
            imu = read_imu(d / "imu.csv") if (d / "imu.csv").exists() else None
            config = d / "vehicle.toml"
            fusion = fusion_settings(config) if config.exists() else FusionSettings()
            without = fusion.model_copy(
                update={"filter": fusion.filter.model_copy(update={"scatter_window": 0})}
            )
            detections: list[dict[str, m.Detection]] = []
            _frames, fps, _counts = replay(
                video,
                mounting=mounting,
                progress=False,
                fusion=fusion,
                imu=imu,
                detections=detections,
            )
            rows = []
            for std in jitters:
                draws = [0] if std <= 0 else seeds
                per: dict[str, list[float | None]] = {"measured": [], "without": []}
                best: list[str | None] = []
                for seed in draws:
                    rng = np.random.default_rng([seed, vi, int(round(std * 1e6))])
                    dets = jittered(detections, std, rng)
                    for key, settings in (("measured", fusion), ("without", without)):
                        frames, _ = refuse(dets, fps, fusion=settings, imu=imu)
                        fb = figures(frames, truth, fps, fusion=settings)["fused_vs_best"]
                        per[key].append(fb["ratio"])
                        if key == "measured":
                            best.append(fb["detector"])
                rows.append(
                    {
                        "jitter": std,
                        "best_detector": best,
                        "ratio": _median(per["measured"]),
                        "ratio_without_scatter": _median(per["without"]),
                        "ratios": per["measured"],
                        "ratios_without_scatter": per["without"],
                    }
                )
            videos.append({"video": str(d), "frames": len(detections), "rows": rows})
            bar.advance(task)
    summary = []
    for k, std in enumerate(jitters):
        got = [v["rows"][k]["ratio"] for v in videos if v["rows"][k]["ratio"] is not None]
        old = [
            v["rows"][k]["ratio_without_scatter"]
            for v in videos
            if v["rows"][k]["ratio_without_scatter"] is not None
        ]
        summary.append(
            {
                "jitter": std,
                "median_ratio": _median(got),
                "median_ratio_without_scatter": _median(old),
                "videos_scored": len(got),
                "videos_meeting_target": sum(1 for r in got if r <= TARGET_RATIO),
            }
        )
    return {"target_ratio": TARGET_RATIO, "seeds": seeds, "videos": videos, "summary": summary}


def _median(xs: list[float | None]) -> float | None:
    vals = [x for x in xs if x is not None]
    return statistics.median(vals) if vals else None


def _fmt(x: float | None) -> str:
    return "-" if x is None else f"{x:.3f}"


def _table(result: dict[str, Any]) -> None:
    console = Console()
    t = Table(title="fused RMSE of ex / best detector's, same frames (with / without scatter)")
    t.add_column("video")
    jitters = [s["jitter"] for s in result["summary"]]
    for std in jitters:
        t.add_column(f"jitter {std:g}", justify="right")
    for v in result["videos"]:
        t.add_row(
            Path(v["video"]).name,
            *(f"{_fmt(r['ratio'])} / {_fmt(r['ratio_without_scatter'])}" for r in v["rows"]),
        )
    t.add_row(
        "median",
        *(
            f"{_fmt(s['median_ratio'])} / {_fmt(s['median_ratio_without_scatter'])}"
            for s in result["summary"]
        ),
    )
    t.add_row(
        f"<= {result['target_ratio']:g}",
        *(f"{s['videos_meeting_target']} of {s['videos_scored']}" for s in result["summary"]),
    )
    console.print(t)


def entry(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="swarmdock bench fusion",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "directories", nargs="+", type=Path, metavar="DIR", help="swarmdock dataset --video output"
    )
    parser.add_argument(
        "--jitter",
        type=float,
        nargs="+",
        default=[0.0, 0.005, 0.01, 0.02],
        help="stds of the white noise added to every detection (normalised units; 0: as "
        "recorded; default 0 0.005 0.01 0.02)",
    )
    parser.add_argument(
        "--seeds", type=int, nargs="+", default=[1, 2], help="one draw of the noise per seed"
    )
    parser.add_argument(
        "--mounting",
        type=m.Mounting,
        choices=list(m.Mounting),
        default=m.Mounting.UPRIGHT,
        help="how the videos were filmed (default upright, as swarmdock dataset --video writes)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    if any(s < 0 or s > 0.5 for s in args.jitter):
        parser.error("--jitter: each std must be within 0-0.5 (normalised units)")
    try:
        result = run(
            args.directories,
            jitters=args.jitter,
            seeds=args.seeds,
            mounting=args.mounting,
            progress=sys.stderr.isatty(),
        )
    except ToolError as exc:
        print(f"swarmdock bench fusion: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(result))
    else:
        _table(result)
    return 0
