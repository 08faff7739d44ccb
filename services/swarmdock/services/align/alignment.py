"""Pan fine-alignment: find the dock's fixed parts (servo housing, prong bases) in the frame by
SIFT features and a FLANN matcher against a template, and say how far the pan is off."""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from swarmdock.schemas.messages import Mounting


@dataclass(frozen=True)
class Alignment:
    offset_px: float  # where the dock's centre is, right of the image centre (upright px)
    offset_rad: float  # pan correction: add this to the pan's offset
    matches: int


class DockAligner:
    def __init__(
        self,
        template_bgr: NDArray[np.uint8],
        *,
        focal_px: float = 525.0,
        strip_fraction: float = 0.22,
        min_matches: int = 8,
        ratio: float = 0.75,
    ) -> None:
        self.sift = cv2.SIFT_create()  # type: ignore[attr-defined]
        self.template = cv2.cvtColor(template_bgr, cv2.COLOR_BGR2GRAY)
        self.kp_t, self.des_t = self.sift.detectAndCompute(self.template, None)
        if self.des_t is None or len(self.kp_t) < min_matches:
            raise ValueError("dock template has too few SIFT features")
        self.flann = cv2.FlannBasedMatcher({"algorithm": 1, "trees": 5}, {"checks": 50})
        self.focal_px = focal_px
        self.strip_fraction = strip_fraction
        self.min_matches = min_matches
        self.ratio = ratio

    def measure(self, frame: NDArray[np.uint8], mounting: Mounting) -> Alignment | None:
        """The dock's offset in this frame, or None when it cannot be found reliably."""
        up: np.ndarray = frame
        if mounting == Mounting.CW90:
            up = np.asarray(cv2.rotate(frame, cv2.ROTATE_90_CLOCKWISE))
        elif mounting == Mounting.CCW90:
            up = np.asarray(cv2.rotate(frame, cv2.ROTATE_90_COUNTERCLOCKWISE))
        h, w = up.shape[:2]
        y0 = int(h * (1 - self.strip_fraction))
        strip = cv2.cvtColor(up[y0:], cv2.COLOR_BGR2GRAY) if up.ndim == 3 else up[y0:]
        kp, des = self.sift.detectAndCompute(strip, None)
        if des is None or len(kp) < 2:
            return None
        pairs = self.flann.knnMatch(self.des_t, des, k=2)
        good = [p[0] for p in pairs if len(p) == 2 and p[0].distance < self.ratio * p[1].distance]
        if len(good) < self.min_matches:
            return None
        # each match votes for where the template's centre lies in the strip
        tw = self.template.shape[1]
        votes = np.array(
            [kp[g.trainIdx].pt[0] - (self.kp_t[g.queryIdx].pt[0] - tw / 2) for g in good]
        )
        centre = float(np.median(votes))
        inliers = int(np.sum(np.abs(votes - centre) < 4.0))
        if inliers < self.min_matches:
            return None
        offset_px = centre - w / 2
        # the dock appears right of centre when the camera looks left of it: turn right (+)
        return Alignment(offset_px, math.atan2(offset_px, self.focal_px), inliers)
