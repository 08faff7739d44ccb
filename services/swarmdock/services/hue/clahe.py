"""OpenCV's CLAHE, evaluated only at the pixels the hue mask still keeps (pure numpy + OpenCV).

The detector thresholds CLAHE(V) only where a pixel is already red and saturated: on water a
few hundred of the ROI's ~200 k pixels. ``cv2.CLAHE.apply`` equalises all of them (~1 ms a
frame, the dearest step of the detector). CLAHE is local: a pixel's value comes from the
clipped-histogram tables of the (at most four) tiles around it, bilinearly blended, so only
the tiles next to a kept pixel need a table. :func:`clahe_at` computes those tables and
values exactly as OpenCV's CPU code does (``modules/imgproc/src/clahe.cpp``: the reflected
border when the size is not a multiple of the grid, the integer clip limit and round-robin
redistribution, the float32 scale and blend, rounding to nearest), so the mask is the same
bit for bit; a test holds it to ``cv2.createCLAHE`` on rendered frames and random images.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

_HIST = 256


def _luts(
    src: NDArray[np.uint8],
    tiles: NDArray[np.intp],
    tile_w: int,
    tile_h: int,
    grid: int,
    clip_limit: float,
) -> NDArray[np.uint8]:
    """The equalisation table of each tile index in ``tiles`` (row-major over the grid)."""
    total = tile_w * tile_h
    hist = np.empty((len(tiles), _HIST), np.int64)
    for i, k in enumerate(tiles):
        ty, tx = divmod(int(k), grid)
        tile = src[ty * tile_h : (ty + 1) * tile_h, tx * tile_w : (tx + 1) * tile_w]
        hist[i] = cv2.calcHist([tile], [0], None, [_HIST], [0, _HIST]).ravel()
    if clip_limit > 0:
        limit = max(int(clip_limit * total / _HIST), 1)
        clipped = np.maximum(hist - limit, 0).sum(axis=1)
        np.minimum(hist, limit, out=hist)
        batch, residual = np.divmod(clipped, _HIST)
        hist += batch[:, None]
        # the remainder one each to bins 0, step, 2 step, ... (step = 256 // remainder)
        step = np.maximum(_HIST // np.maximum(residual, 1), 1)[:, None]
        bins = np.arange(_HIST)[None, :]
        hist += (bins % step == 0) & (bins // step < residual[:, None])
    sums = np.cumsum(hist, axis=1).astype(np.float32)
    scale = np.float32(_HIST - 1) / np.float32(total)
    return np.asarray(np.clip(np.rint(sums * scale), 0, 255), np.uint8)


def clahe_at(
    v: NDArray[np.uint8],
    ys: NDArray[np.intp],
    xs: NDArray[np.intp],
    *,
    clip_limit: float,
    grid: int,
) -> NDArray[np.uint8]:
    """``cv2.createCLAHE(clip_limit, (grid, grid)).apply(v)[ys, xs]``, computing only the tiles
    those pixels need."""
    h, w = v.shape[:2]
    if h % grid == 0 and w % grid == 0:
        src = v
    else:  # OpenCV pads both sides whenever either is not a multiple (a whole tile's worth)
        border = cv2.copyMakeBorder(
            v, 0, grid - h % grid, 0, grid - w % grid, cv2.BORDER_REFLECT_101
        )
        src = np.asarray(border, np.uint8)
    tile_w, tile_h = src.shape[1] // grid, src.shape[0] // grid
    # float32 throughout, in OpenCV's order of operations
    txf = xs.astype(np.float32) * (np.float32(1.0) / np.float32(tile_w)) - np.float32(0.5)
    tyf = ys.astype(np.float32) * (np.float32(1.0) / np.float32(tile_h)) - np.float32(0.5)
    tx1, ty1 = np.floor(txf).astype(np.intp), np.floor(tyf).astype(np.intp)
    xa, ya = txf - tx1.astype(np.float32), tyf - ty1.astype(np.float32)
    xa1, ya1 = np.float32(1.0) - xa, np.float32(1.0) - ya
    tx2, ty2 = np.minimum(tx1 + 1, grid - 1), np.minimum(ty1 + 1, grid - 1)
    tx1, ty1 = np.maximum(tx1, 0), np.maximum(ty1, 0)
    corners = [ty1 * grid + tx1, ty1 * grid + tx2, ty2 * grid + tx1, ty2 * grid + tx2]
    present = np.zeros(grid * grid, bool)
    for c in corners:
        present[c] = True
    needed = np.flatnonzero(present)
    row_of = np.cumsum(present) - 1  # tile index -> its row in ``luts``
    luts = _luts(src, needed, tile_w, tile_h, grid, clip_limit)
    val = v[ys, xs]
    l11, l12, l21, l22 = (luts[row_of[c], val].astype(np.float32) for c in corners)
    res = (l11 * xa1 + l12 * xa) * ya1 + (l21 * xa1 + l22 * xa) * ya
    return np.asarray(np.clip(np.rint(res), 0, 255), np.uint8)
