"""The paper's hue-thresholding detector, on the raw (unrotated) frame.

ROI crop -> HSV -> CLAHE on V -> red around hue 0/180, saturated and bright (the paper's two
``inRange``, computed a channel at a time) -> connected components -> by default the blob a
small learned model scores best among the largest (``scorer.py``: the checks below are among
its inputs), else (``selection = "rules"``) the largest blob that passes the heuristics
(minimum size; no large blob high in the image; a plausible aspect; perspective). The paper's ROI drops the upper 25 % of the upright
image; by default the ROI instead starts just above the horizon found in the frame
(``swarmdock.edge.horizon``), and the perspective checks count rows from that horizon over a
range of mast heights and lenses, so no camera calibration is needed. The legacy IR mode
thresholds the IR intensity instead. Pure OpenCV, no Zenoh.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from swarmdock.edge.horizon import ESTIMATE, GivenHorizon, Horizon, given_or_estimated
from swarmdock.schemas import imaging
from swarmdock.schemas.messages import Mounting
from swarmdock.services.hue.clahe import clahe_at
from swarmdock.services.hue.params import HueParams
from swarmdock.services.hue.scorer import (
    MAX_CANDIDATES,
    Geometry,
    blob_features,
    mean_std_u8,
    mean_u8,
    median_u8,
    ring_median,
    scorer_at,
)


@dataclass(frozen=True)
class BlobDetection:
    box_raw_px: tuple[float, float, float, float]  # x_min, y_min, x_max, y_max
    box_norm: tuple[float, float, float, float]
    ex_norm: float
    ey_norm: float
    area_px: int
    score: float


class HueDetector:
    def __init__(self, params: HueParams | None = None) -> None:
        self.params = params or HueParams()
        p = self.params
        self._clahe = cv2.createCLAHE(
            clipLimit=p.clahe_clip, tileGridSize=(p.clahe_tiles, p.clahe_tiles)
        )
        # red: hue in [0, hue_low_max] or [hue_high_min, 180]; OpenCV's 8-bit hue is at most
        # 180, so red is every hue but those strictly between (``_not_red``: one ``inRange``,
        # half the time of a table lookup and the same mask)
        self._not_red = (p.hue_low_max + 1, p.hue_high_min - 1)
        self._last_shape: tuple[int, int] = (-1, -1)
        self.horizon: Horizon | None = None  # of the last frame (horizon mode)
        # the learned selection's model (HueParams has checked that it loads) and the horizon
        # geometry its features measure against, both fixed with the parameters
        self._scorer = scorer_at(p.scorer_path) if p.selection == "learned" else None
        self._geometry = Geometry(
            (p.cap_width_min_m + p.cap_width_max_m) / 2,
            math.sqrt(p.mast_min_m * p.mast_max_m),
            p.focal_max_widths,
        )

    def roi_drop_top(
        self,
        frame_bgr: NDArray[np.uint8],
        mounting: Mounting,
        horizon: GivenHorizon = ESTIMATE,
    ) -> float:
        """Share of the upright image above the ROI, for this frame (``horizon``: the frame's,
        when the camera found it already)."""
        p = self.params
        if p.roi_mode == "fixed":
            self.horizon = None
            return p.roi_drop_top
        self.horizon = given_or_estimated(horizon, frame_bgr, mounting)
        if self.horizon is None:
            return p.roi_fallback_drop_top
        up_h = imaging.upright_size(frame_bgr.shape[1], frame_bgr.shape[0], mounting)[1]
        return min(0.9, max(0.0, self.horizon.top_px() / up_h - p.horizon_margin_top))

    def mask(
        self,
        frame_bgr: NDArray[np.uint8],
        mounting: Mounting,
        horizon: GivenHorizon = ESTIMATE,
    ) -> tuple[NDArray[np.uint8], tuple[int, int, int, int]]:
        h, w = frame_bgr.shape[:2]
        roi = imaging.roi_raw_px(w, h, mounting, self.roi_drop_top(frame_bgr, mounting, horizon))
        crop = frame_bgr[roi[1] : roi[3], roi[0] : roi[2]]
        hsv = cv2.cvtColor(crop, cv2.COLOR_BGR2HSV)
        hch, sch, vch = cv2.split(hsv)
        self._value = vch  # before CLAHE: the neck check compares raw brightness
        self._sat = sch  # the contrast check compares a blob's saturation with its ring
        # the paper's two inRange on (H, S, CLAHE(V)), one channel at a time: the same mask
        # for a third of the time, and CLAHE (the dearest step) only at the red, saturated
        # pixels there are to keep (``clahe.clahe_at``), or over the whole ROI when they are many
        p = self.params
        not_red = cv2.inRange(hch, *self._not_red)  # none when the bounds cross: all red
        if p.sat_min > 0:  # saturated and not "not red" (a saturating subtraction: and-not)
            m = cv2.threshold(sch, p.sat_min - 1, 255, cv2.THRESH_BINARY)[1]
            cv2.subtract(m, not_red, m)
        else:
            m = cv2.bitwise_not(not_red)
        kept = cv2.countNonZero(m) if p.val_min > 0 else 0
        if kept > 0 and kept * 16 <= m.size:
            # few red, saturated pixels (water): CLAHE at those only, the same values
            xy = cv2.findNonZero(m).reshape(-1, 2)
            xs, ys = xy[:, 0].astype(np.intp), xy[:, 1].astype(np.intp)
            v_eq_px = clahe_at(
                np.asarray(vch, np.uint8), ys, xs, clip_limit=p.clahe_clip, grid=p.clahe_tiles
            )
            dark = v_eq_px < p.val_min
            m[ys[dark], xs[dark]] = 0
        elif kept:
            v_eq = self._clahe.apply(vch)
            cv2.bitwise_and(m, cv2.threshold(v_eq, p.val_min - 1, 255, cv2.THRESH_BINARY)[1], m)
        return np.asarray(m, np.uint8), roi

    def detect(
        self,
        frame_bgr: NDArray[np.uint8],
        mounting: Mounting,
        horizon: GivenHorizon = ESTIMATE,
    ) -> BlobDetection | None:
        """The best blob in a frame; ``horizon``: the frame's horizon when the camera found it
        already (its header's), else the detector estimates it."""
        m, roi = self.mask(frame_bgr, mounting, horizon)
        self._last_shape = m.shape[:2]
        return self._best_blob(
            m, roi, frame_bgr.shape[1], frame_bgr.shape[0], mounting, colour=True
        )

    def candidates(
        self,
        frame_bgr: NDArray[np.uint8],
        mounting: Mounting,
        horizon: GivenHorizon = ESTIMATE,
    ) -> tuple[list[BlobDetection], list[list[float]]]:
        """The largest blobs of the frame's mask with their rows of ``scorer.FEATURES``, as
        the learned selection sees them (``swarmdock train-hue-scorer`` learns from these)."""
        m, roi = self.mask(frame_bgr, mounting, horizon)
        self._last_shape = m.shape[:2]
        comps = _components(m)
        if comps is None:
            return [], []
        w, h = frame_bgr.shape[1], frame_bgr.shape[0]
        return self.candidate_rows(m, comps, roi, w, h, mounting)

    def detect_ir(self, frame: NDArray[np.uint8], mounting: Mounting) -> BlobDetection | None:
        grey = frame if frame.ndim == 2 else cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
        h, w = grey.shape[:2]
        self.horizon = None  # IR: no horizon, the calibrated ROI
        roi = imaging.roi_raw_px(w, h, mounting, self.params.roi_drop_top)
        crop = grey[roi[1] : roi[3], roi[0] : roi[2]]
        _, m = cv2.threshold(crop, self.params.ir_threshold, 255, cv2.THRESH_BINARY)
        self._last_shape = (-1, -1)  # no neck check in IR
        # no colour in IR: the rules choose, whatever the selection
        return self._best_blob(np.asarray(m, np.uint8), roi, w, h, mounting, colour=False)

    def _tilt_rad(self, up_height_px: int) -> float:
        """The camera's tilt below level at this frame: from the horizon seen in it when there
        is one (the mount's real tilt plus the wave pitch of the moment), else the setting."""
        p = self.params
        if self.horizon is None or not p.tilt_from_horizon:
            return p.camera_tilt_rad
        return math.atan2(up_height_px / 2 - self.horizon.y_centre_px, p.focal_px)

    def expected_cap(self, ey_norm: float, up_height_px: int) -> tuple[float, float] | None:
        """(width px, flat-disc aspect) of a cap whose centre is at ``ey_norm``, or None above
        the horizon."""
        p = self.params
        y_from_centre_px = -ey_norm * up_height_px / 2
        alpha = math.atan2(y_from_centre_px, p.focal_px)
        phi = self._tilt_rad(up_height_px) + alpha  # depression below the horizon
        if phi <= 0.01:
            return None
        slant_m = p.cap_above_camera_m / math.sin(phi)
        depth_m = slant_m * math.cos(alpha)
        return p.focal_px * p.cap_width_m / depth_m, math.sin(phi)

    def _plausible_horizon(
        self, box_up: tuple[float, float, float, float], up_w: int, up_h: int
    ) -> bool:
        """Perspective from the frame's own horizon: a cap whose base is ``dy`` rows below the
        horizon is about ``cap_width * dy / mast_height`` pixels wide (the focal length
        cancels), and no flatter than a disc seen through the longest lens."""
        p, hz = self.params, self.horizon
        x0, y0, x1, y1 = box_up
        if hz is None:
            # no horizon in view: it lies above the frame, or haze hides it. Only the flatness
            # check stays, with the horizon assumed at the top (the flattest a disc can look
            # there) and only half that depression (haze hid a horizon inside the frame)
            if p.geometry_without_horizon <= 0 or y1 - y0 < 4 or x1 - x0 < 4:
                return True
            dy = p.geometry_without_horizon * y1
            flat = math.sin(math.atan2(dy, p.focal_max_widths * up_w))
            return (y1 - y0) / max(x1 - x0, 1e-6) >= flat + p.min_height_excess
        dy = y1 - hz.y_at((x0 + x1) / 2)
        if dy < -p.horizon_margin_top * up_h:
            return False  # above the horizon: on the shore or in the sky
        dy = max(dy, 0.0)
        width = x1 - x0
        largest = p.cap_width_max_m * dy / p.mast_min_m
        smallest = p.cap_width_min_m * dy / p.mast_max_m
        if width > p.width_ratio_max * max(largest, p.geometry_min_width_px / 2):
            return False  # far too big for a cap at this row
        if smallest < p.geometry_min_width_px:
            return True  # near the horizon: too small for the finer checks
        if width < p.width_ratio_min * smallest:
            return False
        flat = math.sin(math.atan2(dy, p.focal_max_widths * up_w))
        return (y1 - y0) / max(width, 1e-6) >= flat + p.min_height_excess

    def _plausible(self, ey: float, width_px: float, aspect: float, up_height_px: int) -> bool:
        p = self.params
        expected = self.expected_cap(ey, up_height_px)
        if expected is None:
            # above the horizon of a level camera: only wave pitch can put a cap there
            y_from_centre_px = -ey * up_height_px / 2
            phi = self._tilt_rad(up_height_px) + math.atan2(y_from_centre_px, p.focal_px)
            return phi > -p.horizon_margin_rad and width_px <= p.geometry_min_width_px
        exp_width, flat_aspect = expected
        if width_px > p.width_ratio_max * max(exp_width, p.geometry_min_width_px / 2):
            return False  # far too big for a cap at this row
        if exp_width < p.geometry_min_width_px:
            return True  # too far for the finer checks (wave pitch blurs them)
        if width_px < p.width_ratio_min * exp_width:
            return False
        return aspect >= flat_aspect + p.min_height_excess

    def _stands_out(self, m: NDArray[np.uint8], blob: tuple[int, int, int, int]) -> bool:
        """A cap is far more saturated than the water around it; a red-tinted patch of dusk
        water or a dull red pad is not. Compare the blob's pixels with a ring around its box."""
        sat = getattr(self, "_sat", None)
        if sat is None or sat.shape[:2] != m.shape[:2]:
            return True  # IR mode: no colour
        x, y, bw, bh = blob
        pad = max(2, (bw + bh) // 2)
        y0, y1 = max(0, y - pad), min(m.shape[0], y + bh + pad)
        x0, x1 = max(0, x - pad), min(m.shape[1], x + bw + pad)
        win_m, win_s = m[y0:y1, x0:x1], sat[y0:y1, x0:x1]
        inner = np.zeros(win_m.shape, bool)
        inner[y - y0 : y - y0 + bh, x - x0 : x - x0 + bw] = True
        ring = win_s[~inner]
        blob_px = win_s[inner & (win_m > 0)]
        if ring.size == 0 or blob_px.size == 0:
            return True
        return float(np.mean(blob_px)) - float(np.median(ring)) >= self.params.min_sat_contrast

    def _dark_below(self, blob_roi: tuple[int, int, int, int], mounting: Mounting) -> bool:
        """A cap stands on the aMussel's dark neck; flat debris lies on water. Compare the
        brightness just below the blob (upright) with the water beside it."""
        v = getattr(self, "_value", None)
        if v is None or v.shape[:2] != self._last_shape:
            return True  # IR mode or no value image: nothing to judge with
        below, sides, size = self._neck_strips(v, blob_roi, mounting)
        if size < self.params.neck_min_width_px or below.size == 0 or _empty(sides):
            return True
        return median_u8(below) < self.params.neck_darkness * median_u8(*sides)

    def _neck_ratio(
        self, v: NDArray[np.uint8], blob_roi: tuple[int, int, int, int], mounting: Mounting
    ) -> float:
        """The median brightness just below the blob over the water's beside it (1: unknown)."""
        below, sides, _ = self._neck_strips(v, blob_roi, mounting)
        if below.size == 0 or _empty(sides):
            return 1.0
        return median_u8(below) / max(median_u8(*sides), 1.0)

    @staticmethod
    def _neck_strips(
        v: NDArray[np.uint8], blob_roi: tuple[int, int, int, int], mounting: Mounting
    ) -> tuple[NDArray[np.uint8], tuple[NDArray[np.uint8], NDArray[np.uint8]], int]:
        """The brightness just below the blob (upright), the two strips beside it (views, not
        copied: their medians are taken together), and the blob's width."""
        x, y, bw, bh = blob_roi
        # upright "below" is +raw x for CW90, -raw x for CCW90, +raw y when upright
        if mounting == Mounting.UPRIGHT:
            size, thick = bw, max(2, bh // 2)
            below = v[y + bh : y + bh + thick, x : x + bw]
            sides = (v[y : y + bh, max(0, x - size) : x], v[y : y + bh, x + bw : x + bw + size])
        else:
            size, thick = bh, max(2, bw // 2)
            if mounting == Mounting.CW90:
                below = v[y : y + bh, x + bw : x + bw + thick]
            else:
                below = v[y : y + bh, max(0, x - thick) : x]
            sides = (v[max(0, y - size) : y, x : x + bw], v[y + bh : y + bh + size, x : x + bw])
        return below, sides, size

    def _best_blob(
        self,
        m: NDArray[np.uint8],
        roi: tuple[int, int, int, int],
        w: int,
        h: int,
        mounting: Mounting,
        *,
        colour: bool,
    ) -> BlobDetection | None:
        """The cap's blob: the learned selection's where it runs (it needs colour), else the
        first of the largest that passes the rules and is no other's reflection."""
        comps = _components(m)
        if comps is None:
            return None
        if colour and self._scorer is not None:
            return self._learned_blob(m, comps, roi, w, h, mounting)
        passed = [b.detection for b in self._largest(m, comps, roi, w, h, mounting) if b.passes]
        for cand in passed:
            if not any(_reflection_of(cand, other) for other in passed if other is not cand):
                return cand
        return None

    def _largest(
        self,
        m: NDArray[np.uint8],
        comps: Components,
        roi: tuple[int, int, int, int],
        w: int,
        h: int,
        mounting: Mounting,
    ) -> list[_Blob]:
        """The largest few components (everything after is smaller still), each with the
        rules' verdict."""
        p = self.params
        up_w, up_h = imaging.upright_size(w, h, mounting)
        out: list[_Blob] = []
        for k in comps.order[:MAX_CANDIDATES]:
            x, y, bw, bh, area = (int(v) for v in comps.stats[k, :5])
            if area < p.min_area_px:
                break
            cand = self._candidate((x, y, bw, bh, area), roi, w, h, mounting)
            ok = self._passes(cand, m, (x, y, bw, bh), up_w, up_h, w, h, mounting)
            out.append(_Blob(int(k), (x, y, bw, bh), cand, ok))
        return out

    def _candidate(
        self,
        stat: tuple[int, int, int, int, int],
        roi: tuple[int, int, int, int],
        w: int,
        h: int,
        mounting: Mounting,
    ) -> BlobDetection:
        """A component (ROI pixels: x, y, width, height, area) as a detection in the frame."""
        x, y, bw, bh, area = stat
        box = (
            float(x + roi[0]),
            float(y + roi[1]),
            float(x + roi[0] + bw),
            float(y + roi[1] + bh),
        )
        norm = imaging.raw_box_to_norm(box, w, h, mounting)
        ex, ey = (norm[0] + norm[2]) / 2, (norm[1] + norm[3]) / 2
        return BlobDetection(box, norm, ex, ey, area, float(min(1.0, area / max(1.0, bw * bh))))

    def _passes(
        self,
        cand: BlobDetection,
        m: NDArray[np.uint8],
        blob_roi: tuple[int, int, int, int],
        up_w: int,
        up_h: int,
        w: int,
        h: int,
        mounting: Mounting,
    ) -> bool:
        """Every check of the rules (the paper's two heuristics and ours)."""
        p, norm = self.params, cand.box_norm
        width_up = (norm[2] - norm[0]) * up_w / 2
        height_up = (norm[3] - norm[1]) * up_h / 2
        aspect = height_up / max(width_up, 1e-6)
        if cand.area_px > p.max_area_high_px and cand.ey_norm > p.high_ey:
            return False  # a very large blob high in the image: not an aMussel
        if width_up >= 4 and not p.min_aspect <= aspect <= p.max_aspect:
            return False  # flat debris, or a long streak of glare
        if p.geometry_checks:
            if p.geometry == "calibrated":
                if not self._plausible(cand.ey_norm, width_up, aspect, up_h):
                    return False
            else:
                box_up = imaging.raw_box_to_upright_px(cand.box_raw_px, w, h, mounting)
                if not self._plausible_horizon(box_up, up_w, up_h):
                    return False
        if p.neck_check and not self._dark_below(blob_roi, mounting):
            return False
        return not (p.min_sat_contrast > 0 and not self._stands_out(m, blob_roi))

    def _learned_blob(
        self,
        m: NDArray[np.uint8],
        comps: Components,
        roi: tuple[int, int, int, int],
        w: int,
        h: int,
        mounting: Mounting,
    ) -> BlobDetection | None:
        """The best-scored of the largest blobs, when it scores the threshold (scorer.py)."""
        cands, rows = self.candidate_rows(m, comps, roi, w, h, mounting)
        if not cands:
            return None
        assert self._scorer is not None
        prob = self._scorer.probability(np.asarray(rows, np.float64))
        best = int(np.argmax(prob))
        p = self.params
        floor = self._scorer.threshold if p.score_min is None else p.score_min
        if prob[best] < floor:
            return None
        c = cands[best]
        return BlobDetection(
            c.box_raw_px, c.box_norm, c.ex_norm, c.ey_norm, c.area_px, float(prob[best])
        )

    def candidate_rows(
        self,
        m: NDArray[np.uint8],
        comps: Components,
        roi: tuple[int, int, int, int],
        w: int,
        h: int,
        mounting: Mounting,
    ) -> tuple[list[BlobDetection], list[list[float]]]:
        """The largest blobs and their rows of ``scorer.FEATURES`` (the trainer reads these)."""
        labels, offset = comps.labels, comps.offset
        up_w, up_h = imaging.upright_size(w, h, mounting)
        roi_h, roi_w = m.shape[:2]
        sat = np.asarray(self._sat, np.uint8)
        val = np.asarray(self._value, np.uint8)
        picked = self._largest(m, comps, roi, w, h, mounting)
        if not picked:
            return [], []
        largest = picked[0].detection.area_px
        rows: list[list[float]] = []
        for rank, blob in enumerate(picked):
            k, (x, y, bw, bh), cand = blob.label, blob.roi_box, blob.detection
            area = cand.area_px
            inside = (
                labels[y - offset[1] : y - offset[1] + bh, x - offset[0] : x - offset[0] + bw] == k
            )
            # numpy's mean and spread, not OpenCV's (1e-14 apart): the shipped scorer was
            # trained on these exact values, and its training is only reproduced from them
            sat_in = sat[y : y + bh, x : x + bw][inside]
            val_in = val[y : y + bh, x : x + bw][inside]
            sat_mean = mean_u8(sat_in)
            val_mean, val_std = mean_std_u8(val_in)
            at_edge = x == 0 or y == 0 or x + bw >= roi_w or y + bh >= roi_h
            box_up = imaging.raw_box_to_upright_px(cand.box_raw_px, w, h, mounting)
            base = (
                None
                if self.horizon is None
                else box_up[3] - self.horizon.y_at((box_up[0] + box_up[2]) / 2)
            )
            below = any(
                _reflection_of(cand, other.detection) for other in picked if other is not blob
            )
            rows.append(
                blob_features(
                    area_px=area,
                    width_up_px=box_up[2] - box_up[0],
                    height_up_px=box_up[3] - box_up[1],
                    fill=area / max(1, bw * bh),
                    ey_norm=cand.ey_norm,
                    base_below_horizon_px=base,
                    up_w=up_w,
                    up_h=up_h,
                    rules_pass=blob.passes,
                    sat=(sat_mean, ring_median(sat, (x, y, bw, bh))),
                    val=(val_mean, ring_median(val, (x, y, bw, bh))),
                    val_std=val_std,
                    neck_ratio=self._neck_ratio(val, (x, y, bw, bh), mounting),
                    at_edge=at_edge,
                    rank=rank,
                    area_largest_px=largest,
                    below_another=below,
                    n_candidates=len(picked),
                    geometry=self._geometry,
                )
            )
        return [b.detection for b in picked], rows


@dataclass(frozen=True)
class _Blob:
    """One of the largest components: its label, its box in ROI pixels (x, y, width,
    height), as a detection, and whether the rules pass it."""

    label: int
    roi_box: tuple[int, int, int, int]
    detection: BlobDetection
    passes: bool


@dataclass(frozen=True)
class Components:
    """The mask's components: ``labels`` of the window at ``offset`` (ROI pixels), ``stats``
    in ROI pixels, and the labels by area, largest first (``order``)."""

    labels: NDArray[np.int32]
    offset: tuple[int, int]
    stats: NDArray[np.int32]
    order: NDArray[np.intp]


def _components(m: NDArray[np.uint8]) -> Components | None:
    """The mask's components; None when the mask is empty."""
    # components only inside the box around every mask pixel (sparse on water), by the
    # block-based algorithm (BBDT): a third of the default's time, the same components
    bx, by, bw_all, bh_all = cv2.boundingRect(m)
    if bw_all == 0:
        return None
    n, labels, stats, _ = cv2.connectedComponentsWithStatsWithAlgorithm(
        m[by : by + bh_all, bx : bx + bw_all], 8, cv2.CV_32S, cv2.CCL_GRANA
    )
    if n <= 1:
        return None
    stats[:, cv2.CC_STAT_LEFT] += bx
    stats[:, cv2.CC_STAT_TOP] += by
    order = np.argsort(-stats[1:, cv2.CC_STAT_AREA]) + 1
    return Components(np.asarray(labels, np.int32), (bx, by), np.asarray(stats, np.int32), order)


def _empty(windows: tuple[NDArray[np.uint8], ...]) -> bool:
    return all(w.size == 0 for w in windows)


def _reflection_of(cand: BlobDetection, other: BlobDetection) -> bool:
    """True when ``cand`` sits right below ``other`` (upright), about as wide: its reflection."""
    cx0, _, cx1, cy1 = cand.box_norm
    ox0, oy0, ox1, oy1 = other.box_norm
    o_w, o_h = ox1 - ox0, oy1 - oy0
    centred = abs((cx0 + cx1) / 2 - (ox0 + ox1) / 2) < 0.6 * o_w
    below = cy1 <= oy0 + 0.2 * o_h and oy0 - cy1 < 2.0 * o_h
    return centred and below and other.area_px >= 0.25 * cand.area_px
