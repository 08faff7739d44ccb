"""``swarmdock bench horizon``: how often the horizon estimate finds a horizon in view, and
how far off it is.

Both detectors start their ROI just above the horizon found in a frame (the whole frame when
none is found), and the hue detector takes the camera's tilt from it. This renders frames from
the lake camera and the harbour camera, whose random cameras (mast, tilt, roll, lens) know
where the true horizon lies (the row ``height / 2 - focal * tan(tilt)`` at the centre), and
runs ``swarmdock.edge.horizon.estimate_horizon`` on each, as the camera service does:

* in view (the true row between 3 % and 60 % of the height, where the estimate looks): found
  within 3 % of the height, found above (a shore's tree line: the safe side), found below (the
  water's edge at a near quay, lower than the true horizon by about mast / distance, or a band
  of light on the water: a crop there can cut a cap away), or missed;
* out of view: a line found anyway;
* the caps in frames with a line, and those the ROI would cut: the cap's top above the line
  less the nn's default margin (4 % of the height).

Our renderers only, so the figures are in-domain for the lake camera (the network trains on
it) and ours for the harbour camera; a real camera's horizon is not measured here. Seeded: the
same arguments give the same counts (the milliseconds are this machine's).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from rich.console import Console
from rich.progress import Progress
from rich.table import Table

from swarmdock.edge.horizon import estimate_horizon

#: the true horizon's row counts as in view between these shares of the height (the estimate
#: looks no lower than 60 %: ``estimate_horizon``'s ``max_row_fraction``)
IN_VIEW = (0.03, 0.6)
#: out of view: above the top by this share, or below this share of the height
OUT_OF_VIEW = (-0.02, 0.7)
#: a line within this share of the height from the true row is on it
WITHIN = 0.03
#: the ROI starts this share of the height above the line (the nn's and hue's default
#: ``horizon_margin_top``)
ROI_MARGIN = 0.04
SOURCES = ("lake", "harbour")


def _renderer(source: str) -> tuple[Callable[..., Any], Callable[..., Any]]:
    if source == "lake":
        from swarmdock.sim.lake import random_camera, render_lake

        return random_camera, render_lake
    from swarmdock.sim.harbour import random_camera as harbour_camera
    from swarmdock.sim.harbour import render_harbour

    return harbour_camera, render_harbour


def run_source(
    source: str, frames: int, seed: int, *, progress: Callable[[], None] | None = None
) -> dict[str, Any]:
    """The counts for ``frames`` frames of one source (seeded)."""
    camera_of, render = _renderer(source)
    rng = np.random.default_rng(seed)
    n = dict.fromkeys(
        ("in_view", "within", "above", "below", "missed", "out_of_view", "found_out_of_view"), 0
    )
    caps = cut = 0
    errors: list[float] = []
    ms: list[float] = []
    for _ in range(frames):
        cam = camera_of(rng)
        img, boxes = render(rng, camera=cam)
        h = cam.height_px
        true_row = h / 2 - cam.focal_px * float(np.tan(cam.tilt_rad))
        t0 = time.perf_counter()
        line = estimate_horizon(img)
        ms.append((time.perf_counter() - t0) * 1e3)
        share = true_row / h
        if IN_VIEW[0] < share < IN_VIEW[1]:
            n["in_view"] += 1
            if line is None:
                n["missed"] += 1
            else:
                error = (line.y_centre_px - true_row) / h  # + : below the true horizon
                errors.append(abs(error))
                n["within" if abs(error) <= WITHIN else "below" if error > 0 else "above"] += 1
        elif share < OUT_OF_VIEW[0] or share > OUT_OF_VIEW[1]:
            n["out_of_view"] += 1
            n["found_out_of_view"] += int(line is not None)
        if line is not None:
            for b in boxes:
                caps += 1
                roi_top = line.y_at((b.x_min + b.x_max) / 2) - ROI_MARGIN * h
                cut += int(b.y_min < roi_top - 2)  # 2 px: the crop's rounding
        if progress is not None:
            progress()
    return {
        **n,
        "found_in_view_share": round((n["in_view"] - n["missed"]) / n["in_view"], 3)
        if n["in_view"]
        else None,
        "median_abs_error_share": round(statistics.median(errors), 4) if errors else None,
        "caps_in_frames_with_a_line": caps,
        "caps_cut_by_the_roi": cut,
        "ms_per_estimate_p50": round(statistics.median(ms), 3) if ms else None,
    }


def run(sources: Sequence[str], frames: int, seed: int, *, progress: bool = True) -> dict[str, Any]:
    out: dict[str, Any] = {"frames": frames, "seed": seed, "sources": {}}
    with Progress(disable=not progress, transient=True, console=Console(stderr=True)) as bar:
        for source in sources:
            task = bar.add_task(f"{source} camera", total=frames)

            def advance(task: Any = task) -> None:
                bar.advance(task)

            # each source its own stream of the seed, so adding one changes no other's counts
            out["sources"][source] = run_source(
                source, frames, seed + 1000 * SOURCES.index(source), progress=advance
            )
    return out


_ROWS = (
    ("in_view", "frames with the horizon in view"),
    ("within", f"  found within {WITHIN:.0%} of the height"),
    ("above", "  found above it (a tree line)"),
    ("below", "  found below it (a near quay or a band on the water)"),
    ("missed", "  not found"),
    ("found_in_view_share", "  share found"),
    ("median_abs_error_share", "  median error (share of the height)"),
    ("out_of_view", "frames with the horizon out of view"),
    ("found_out_of_view", "  a line found anyway"),
    ("caps_in_frames_with_a_line", "caps in frames with a line"),
    ("caps_cut_by_the_roi", f"  cut by the ROI ({ROI_MARGIN:.0%} above the line)"),
    ("ms_per_estimate_p50", "ms per estimate (p50)"),
)


def _table(result: dict[str, Any]) -> None:
    table = Table(
        title=f"horizon estimate, {result['frames']} frames a camera, seed {result['seed']}"
    )
    table.add_column("")
    for source in result["sources"]:
        table.add_column(f"{source} camera", justify="right")
    for key, label in _ROWS:
        table.add_row(label, *(str(r[key]) for r in result["sources"].values()))
    Console().print(table)


def entry(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="swarmdock bench horizon",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--frames", type=int, default=300, help="frames rendered from each camera (300)"
    )
    parser.add_argument("--seed", type=int, default=777, help="the frames' seed (777)")
    parser.add_argument(
        "--source",
        action="append",
        choices=SOURCES,
        help="a camera to render (repeat; default both)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    if args.frames < 1:
        parser.error("--frames: at least 1")
    sources = list(dict.fromkeys(args.source or SOURCES))
    result = run(sources, args.frames, args.seed, progress=sys.stderr.isatty())
    if args.json:
        print(json.dumps(result))
    else:
        _table(result)
    return 0
