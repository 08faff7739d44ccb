"""Each renderer labels a cap where it draws it, to a small part of a pixel.

Issue 12's figures are sub-pixel (the detectors' RMSE of ex is ~0.5-1 px), so a label that sits
half a pixel off the drawing is most of the error it reports. OpenCV puts an integer vertex or
centre at its pixel's centre; the labels are in continuous coordinates (pixel k spans [k, k+1)).
To stop 56 every renderer's labels sat 0.25-0.5 px up and left of the caps it drew.

Measured from outside the renderer: each frame rendered twice, with the cap and with it far
away, and the cap's left and right edges found where the change is half its height along rows
through the cap's middle (interpolated between pixel centres), against the label box."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from numpy.typing import NDArray

from swarmdock.sim import harbour, lake
from swarmdock.sim.render import CameraModel, Renderer
from swarmdock.tools.dataset import random_scene

Img = NDArray[np.uint8]


def drawn_centre(a: Img, b: Img, lo: float, hi: float, r0: int, r1: int, axis: int) -> float | None:
    """The middle of the half-height edges of ``a``'s change from ``b`` across [lo, hi] (±4 px)
    along ``axis`` (1: columns of rows r0..r1; 0: rows of columns r0..r1), the median line's."""
    d = np.abs(a.astype(float) - b.astype(float)).max(-1)
    if axis == 0:
        d = d.T
    x0, x1 = max(0, int(lo) - 4), min(d.shape[1], int(hi) + 5)
    mids = []
    for r in range(r0, r1 + 1):
        line = d[r, x0:x1]
        if line.max() < 20:
            continue
        half = line.max() / 2
        over = np.nonzero(line >= half)[0]
        i, j = int(over[0]), int(over[-1])
        if i == 0 or j + 1 == len(line):
            continue  # cut by the window: no edge to find
        left = i - 1 + (half - line[i - 1]) / (line[i] - line[i - 1]) + 0.5
        right = j + (line[j] - half) / (line[j] - line[j + 1]) + 0.5
        mids.append(x0 + (left + right) / 2)
    return float(np.median(mids)) if mids else None


def _camera_renderer(
    fn: Callable[..., tuple[Img, list[object]]], cameras: object
) -> Callable[[int], float | None]:
    def offset(k: int) -> float | None:
        cam = cameras.random_camera(np.random.default_rng(100 + k), landscape=True)  # type: ignore[attr-defined]
        kw = {"n_caps": 0, "frame_rng": np.random.default_rng(5), "camera": cam}
        a, boxes = fn(np.random.default_rng(k), caps=[(1.5 + k % 4, 0.05)], **kw)
        b, _ = fn(np.random.default_rng(k), caps=[(900.0, 0.05)], **kw)
        if not boxes:
            return None
        box = boxes[0]
        h = box.y_max - box.y_min  # type: ignore[attr-defined]
        r0, r1 = int(box.y_min + 0.2 * h), int(box.y_min + 0.5 * h)  # type: ignore[attr-defined]
        c = drawn_centre(a, b, box.x_min, box.x_max, r0, r1, axis=1)  # type: ignore[attr-defined]
        return None if c is None else c - (box.x_min + box.x_max) / 2  # type: ignore[attr-defined]

    return offset


def _twin_offset(k: int) -> float | None:
    """The twin: one aMussel of a random scene, drawn and not (its raw frame is cw90: the
    upright image's columns are the raw frame's rows)."""
    world = random_scene(np.random.default_rng(k), index=k)
    for mus in world.amussels:
        one = world.model_copy(update={"amussels": [mus], "distractors": []})
        none = world.model_copy(update={"amussels": [], "distractors": []})
        a = Renderer(CameraModel(), seed=1).render(one)
        b = Renderer(CameraModel(), seed=1).render(none)
        if not a.truths or a.truths[0].visible_fraction < 0.9 or a.truths[0].width_px < 12:
            continue
        x0, y0, x1, y1 = a.truths[0].box_raw_px
        r0, r1 = int(x0 + 0.3 * (x1 - x0)), int(x0 + 0.7 * (x1 - x0))
        c = drawn_centre(a.raw, b.raw, y0, y1, r0, r1, axis=0)
        return None if c is None else c - (y0 + y1) / 2
    return None


@pytest.mark.parametrize(
    ("name", "caps"),
    # the cameras' caps are shaded, worn and highlighted, so one cap's edges scatter by a few
    # tenths of a pixel: twenty or thirty of them; the twin's flat ellipses need few
    [("lake", 30), ("harbour", 20), ("twin", 10)],
)
def test_a_cap_is_labelled_where_it_is_drawn(name: str, caps: int) -> None:
    offset = {
        "lake": _camera_renderer(lake.render_lake, lake),
        "harbour": _camera_renderer(harbour.render_harbour, harbour),
        "twin": _twin_offset,
    }[name]
    found: list[float] = []
    for k in range(6 * caps):  # a scene's caps may all be small, cut or hidden
        o = offset(k)
        if o is not None:
            found.append(o)
        if len(found) == caps:
            break
    assert len(found) == caps, found
    # the labels of stop 56 sat 0.25 (lake), ~0.2 (harbour) and ~0.3 px (twin) off
    assert abs(float(np.median(found))) < 0.1, np.round(found, 2)
