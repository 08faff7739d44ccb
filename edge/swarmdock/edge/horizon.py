"""Where is the horizon in a world-upright frame? Estimated from the image, no calibration.

On open water the far edge of the water is the longest horizontal edge in view: sky or shore
above, water below. Each of several vertical strips of a small grey copy votes for the row
with the strongest strip-wide vertical gradient (averaging across the strip keeps long
horizontal edges and cancels glitter, caps and prongs); a line through the agreeing votes is
the horizon (roll tilts it). With too few agreeing strips (the camera looks down at water, fog,
night) there is no estimate and callers fall back to their fixed settings.

Pure numpy + OpenCV; ~0.8 ms on a 640x480 frame here (one core).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, TypeAlias

import cv2
import numpy as np
from numpy.typing import NDArray

from swarmdock.edge.mounting import upright
from swarmdock.schemas import imaging
from swarmdock.schemas.messages import FrameHeader, HorizonLine, Mounting

#: a detector's ``horizon`` argument when it is to find the horizon in the frame itself
ESTIMATE: Literal["estimate"] = "estimate"


@dataclass(frozen=True)
class Horizon:
    """The horizon as a line in upright pixels: ``y = y_centre_px + slope * (x - width / 2)``."""

    y_centre_px: float
    slope: float
    width_px: int
    agreeing: int  # strips whose vote lies on the line

    def y_at(self, x_px: float) -> float:
        return self.y_centre_px + self.slope * (x_px - self.width_px / 2)

    def top_px(self) -> float:
        """The highest point of the line across the frame (smallest y)."""
        return min(self.y_at(0.0), self.y_at(float(self.width_px)))

    def line(self) -> HorizonLine:
        """As a frame header carries it."""
        return HorizonLine(
            y_centre_px=self.y_centre_px,
            slope=self.slope,
            width_px=self.width_px,
            agreeing=self.agreeing,
        )


#: what a detector is told of a frame's horizon: the line, None (there is none), or ESTIMATE
GivenHorizon: TypeAlias = "Horizon | Literal['estimate'] | None"


def of_header(header: FrameHeader) -> GivenHorizon:
    """The horizon a frame's header carries (None: the camera found none), or ``ESTIMATE``
    when the camera made no estimate and the consumer has to."""
    if not header.horizon_estimated:
        return ESTIMATE
    h = header.horizon
    return None if h is None else Horizon(h.y_centre_px, h.slope, h.width_px, h.agreeing)


def given_or_estimated(
    given: GivenHorizon,
    frame_bgr: NDArray[np.uint8],
    mounting: Mounting,
) -> Horizon | None:
    """``given``, or the horizon estimated in the frame when it is ``ESTIMATE``."""
    return estimate_horizon(frame_bgr, mounting) if isinstance(given, str) else given


def estimate_horizon(
    frame_bgr: NDArray[np.uint8],
    mounting: Mounting = Mounting.UPRIGHT,
    *,
    strips: int = 8,
    work_width_px: int = 160,
    min_agreeing: int = 5,
    tolerance_px: float = 3.0,
    min_contrast: float = 4.0,
    max_row_fraction: float = 0.6,
    smoothness: float = 0.8,
    texture_blur_px: float = 1.5,
) -> Horizon | None:
    """The horizon line (upright pixels) of a frame mounted as ``mounting``, or None when no
    long edge stands out. The frame is shrunk before it is turned upright (cheap).

    ``min_contrast``: the strip-mean brightness step (grey levels) an edge needs to vote;
    ``tolerance_px``: how far (in the small copy's pixels) a vote may lie off the line;
    ``max_row_fraction``: a camera on a mast looks level or down, so the horizon lies in the
    upper part of the frame (a line below this share of the height is a wave edge);
    ``smoothness``: sky (or haze, or a far shore) above the line must have at most this share of
    the water's texture below it (median |Laplacian|, so a buoy on the shore does not count,
    after a ``texture_blur_px`` blur, which removes sensor noise), else the edge is a band of
    light on the water."""
    raw_h, raw_w = frame_bgr.shape[:2]
    w = imaging.upright_size(raw_w, raw_h, mounting)[0]
    # shrink by a whole factor (the last few rows and columns dropped): OpenCV's area average
    # has a fast path for it, ~0.1 ms against ~0.3 ms for a fractional one
    factor = max(1, min(round(w / work_width_px), raw_w // 8, raw_h // 8))
    # grey before shrinking: the area average of one channel costs a third that of three
    full = frame_bgr if frame_bgr.ndim == 2 else cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2GRAY)
    cropped = full[: raw_h - raw_h % factor, : raw_w - raw_w % factor]
    small = cv2.resize(cropped, (raw_w // factor, raw_h // factor), interpolation=cv2.INTER_AREA)
    grey = upright(small, mounting).astype(np.float32)
    sh, sw = grey.shape
    grad = cv2.Sobel(cv2.GaussianBlur(grey, (0, 0), 1.0), cv2.CV_32F, 0, 1, ksize=3) / 8.0
    edges = np.linspace(0, sw, strips + 1).astype(int)
    # each strip's mean gradient per row (the border rows skipped), all strips in one pass
    profiles = np.abs(np.add.reduceat(grad[2 : sh - 2], edges[:-1], axis=1) / np.diff(edges))
    rows_k = profiles.argmax(axis=0)
    voting = profiles[rows_k, np.arange(strips)] >= min_contrast
    if int(voting.sum()) < min_agreeing:
        return None
    x = ((edges[:-1] + edges[1:]) / 2.0)[voting]
    y = rows_k[voting] + 2.0
    # every pair of votes proposes a line; the one most votes lie on wins (all pairs at once)
    i, j = np.triu_indices(len(x), 1)
    slopes = (y[j] - y[i]) / (x[j] - x[i])
    inliers = np.abs(y[None, :] - (y[i][:, None] + slopes[:, None] * (x[None, :] - x[i][:, None])))
    support = (inliers <= tolerance_px).sum(axis=1)
    support[np.abs(slopes) > 0.35] = 0  # steeper than ~20 deg of roll: not a horizon
    k = int(np.argmax(support))
    n = int(support[k])
    if n < min_agreeing:
        return None
    on_line = inliers[k] <= tolerance_px
    xl, yl = x[on_line], y[on_line]  # least squares, closed form (np.polyfit's overhead)
    slope = float(((xl - xl.mean()) * (yl - yl.mean())).sum() / ((xl - xl.mean()) ** 2).sum())
    intercept = float(yl.mean() - slope * xl.mean())
    y_mid = intercept + slope * sw / 2
    if y_mid > max_row_fraction * sh:
        return None
    above, below = _texture_bands(grey, intercept, slope, texture_blur_px)
    if above.size and below.size and _median(above) > smoothness * _median(below):
        return None
    y_centre = y_mid * factor
    return Horizon(y_centre_px=float(y_centre), slope=slope, width_px=w, agreeing=n)


def _texture_bands(
    grey: NDArray[np.float32], intercept: float, slope: float, texture_blur_px: float
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """The texture (|Laplacian| after a ``texture_blur_px`` blur) of the pixels just above and
    just below the line ``y = intercept + slope * x``, in bands of 12 % of the height, each in
    row-major order. Only the rows near the line are filtered, with the rows the blur and the
    Laplacian reach beyond them: the same values as the whole frame's, in a third of the time."""
    sh, sw = grey.shape
    band = max(3.0, 0.12 * sh)
    line = intercept + slope * np.arange(sw)
    lo = max(0, int(np.floor(line.min() - band)))
    hi = min(sh, int(np.ceil(line.max() + band)) + 1)
    if hi <= lo:  # the line and its bands lie outside the frame
        return np.empty(0, np.float32), np.empty(0, np.float32)
    reach = (int(math.ceil(4 * texture_blur_px)) + 1 if texture_blur_px > 0 else 0) + 2
    a, b = max(0, lo - reach), min(sh, hi + reach)
    part = grey[a:b]
    smooth = cv2.GaussianBlur(part, (0, 0), texture_blur_px) if texture_blur_px > 0 else part
    texture = np.abs(cv2.Laplacian(smooth, cv2.CV_32F))[lo - a : hi - a]
    rows = np.arange(lo, hi)[:, None] - line[None, :]
    return texture[(rows < -1.5) & (rows > -band)], texture[(rows > 1.5) & (rows < band)]


def _median(values: NDArray[np.float32]) -> np.float32:
    """``np.median`` of a 1-D float32 array without NaN, bit for bit (its partition around the
    middle and the float32 mean of the middle one or two), without its Python overhead."""
    k = values.size // 2
    if values.size % 2:
        return np.partition(values, k)[k]  # type: ignore[no-any-return]
    return np.mean(np.partition(values, (k - 1, k))[k - 1 : k + 1])
