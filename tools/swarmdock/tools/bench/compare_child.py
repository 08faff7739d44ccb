"""One side of ``swarmdock bench compare``: times one kernel with whatever ``swarmdock`` code is
first on the path, and prints ``{"value": ..., "unit": ..., "source": ...}`` as one JSON line (``source``: the file
of the timed module, so the parent can tell whose code ran).

Run by path (``python compare_child.py KERNEL FRAMES REPEATS``), never imported: the parent puts
the revision under test first on ``PYTHONPATH``, so every ``swarmdock`` import here is that
revision's, while this file is the tree's that asked. It uses only what revisions since stop 45
all have (the detectors' ``horizon`` argument, ``bench.speed``'s ``bench_fusion`` and
``run_stack``). Lower is better for every kernel.
"""

from __future__ import annotations

import json
import statistics
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np


def _best_us(fn: Callable[[int], object], n: int, repeats: int) -> float:
    """The fastest of ``repeats`` passes over the ``n`` frames, per frame (us)."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        for i in range(n):
            fn(i)
        best = min(best, (time.perf_counter() - t0) / n)
    return best * 1e6


#: the module each kernel times, whose file the output names (which tree's code ran)
TIMED = {
    "horizon": "swarmdock.edge.horizon",
    "hue": "swarmdock.services.hue.detector",
    "nn": "swarmdock.services.nn.detector",
    "fusion": "swarmdock.services.fusion.filter",
    "onboard": "swarmdock.services.hue.detector",
}


def kernel(name: str, frames: Any, repeats: int) -> tuple[float, str]:
    import cv2

    from swarmdock.edge.horizon import estimate_horizon
    from swarmdock.schemas.messages import Mounting

    cv2.setNumThreads(1)  # one core, as each service runs
    mounting = Mounting.CW90  # the twin's raw frames
    n = len(frames)
    if name == "horizon":
        return _best_us(lambda i: estimate_horizon(frames[i], mounting), n, repeats), "us/frame"
    horizons = [estimate_horizon(f, mounting) for f in frames]  # as the camera sends them
    if name == "hue":
        from swarmdock.services.hue.detector import HueDetector

        hue = HueDetector()
        return _best_us(lambda i: hue.detect(frames[i], mounting, horizons[i]), n, repeats), (
            "us/frame"
        )
    if name == "nn":
        from swarmdock.services.nn.detector import OnnxDetector
        from swarmdock.services.nn.params import SHIPPED_MODEL, SHIPPED_VERIFIER

        nn = OnnxDetector(SHIPPED_MODEL, threads=1, verifier=SHIPPED_VERIFIER)
        return _best_us(lambda i: nn.detect(frames[i], mounting, horizons[i]), n, repeats), (
            "us/frame"
        )
    if name == "fusion":
        from swarmdock.tools.bench.speed import bench_fusion

        return float(bench_fusion(3000, repeats)["value"]), "us/cycle"
    if name == "onboard":
        from swarmdock.tools.bench.speed import ONBOARD_APART, onboard_cpus, run_stack
        from swarmdock.tools.launcher import sim_wiring

        services = [s for s in sim_wiring().services if s != "sim"]
        runs = [
            statistics.median(
                run_stack(
                    fps=10.0,
                    duration_s=15.0,
                    composed=True,
                    encoding="raw",
                    own_clock=True,
                    apart=ONBOARD_APART,
                    cpus=onboard_cpus(services),
                )["latency_stamped_ms"]
            )
            for _ in range(repeats)
        ]
        return statistics.median(runs), "ms p50"
    raise SystemExit(f"unknown kernel {name!r}")


def main(argv: list[str]) -> int:
    name, frames_path, repeats = argv[0], argv[1], int(argv[2])
    frames = np.load(frames_path)["frames"]
    value, unit = kernel(name, [np.ascontiguousarray(f) for f in frames], repeats)
    source = getattr(sys.modules.get(TIMED.get(name, "")), "__file__", "")
    print(json.dumps({"value": value, "unit": unit, "source": source}))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
