"""Is the camera mounted as configured? On open water the sky (or its reflection's brightest,
least saturated band) is at the top of a world-upright picture. Rotating a raw frame by the
configured mounting and finding the sky on another side says the mounting setting is wrong:
a sideways or upside-down picture the network was never trained on, with no other warning.

Pure (numpy + OpenCV), a heuristic: it votes over several frames, and says nothing when no
side stands out (fog, night, a frame full of hull).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import cv2
import numpy as np

from swarmdock.schemas.messages import Mounting

SIDES = ("top", "right", "bottom", "left")
#: a side that is the sky when the image is upright, per mounting error (what to set instead)
_FIX = {
    # where the sky appears after applying the configured mounting -> extra rotation needed
    "right": "rotate 90 deg counter-clockwise more",
    "left": "rotate 90 deg clockwise more",
    "bottom": "rotate 180 deg",
}


def upright(raw: np.ndarray, mounting: Mounting) -> np.ndarray:
    """A raw frame (or any crop of one) turned world-upright."""
    if mounting == Mounting.CW90:
        return np.asarray(cv2.rotate(raw, cv2.ROTATE_90_CLOCKWISE))
    if mounting == Mounting.CCW90:
        return np.asarray(cv2.rotate(raw, cv2.ROTATE_90_COUNTERCLOCKWISE))
    return raw


def to_raw(image_upright: np.ndarray, mounting: Mounting) -> np.ndarray:
    """The inverse of :func:`upright`: a world-upright picture as a camera mounted so sees it."""
    if mounting == Mounting.CW90:
        return np.asarray(cv2.rotate(image_upright, cv2.ROTATE_90_COUNTERCLOCKWISE))
    if mounting == Mounting.CCW90:
        return np.asarray(cv2.rotate(image_upright, cv2.ROTATE_90_CLOCKWISE))
    return image_upright


def sky_side(
    image_upright_bgr: np.ndarray, *, band: float = 0.2, margin: float = 12.0
) -> str | None:
    """The side of an upright image that looks most like sky (bright, unsaturated), or None
    when no side beats the others by ``margin`` (0-255 scale)."""
    small = cv2.resize(image_upright_bgr, (96, 96), interpolation=cv2.INTER_AREA)
    hsv = cv2.cvtColor(small, cv2.COLOR_BGR2HSV).astype(np.float32)
    score = hsv[..., 2] - 0.5 * hsv[..., 1]  # bright and grey-blue beats dark or colourful
    k = max(1, int(96 * band))
    sides = {
        "top": float(score[:k].mean()),
        "bottom": float(score[-k:].mean()),
        "left": float(score[:, :k].mean()),
        "right": float(score[:, -k:].mean()),
    }
    ranked = sorted(sides.items(), key=lambda kv: kv[1], reverse=True)
    if ranked[0][1] - ranked[1][1] < margin:
        return None
    return ranked[0][0]


@dataclass
class MountingCheck:
    """Votes over the first ``frames`` frames; :attr:`verdict` once decided."""

    mounting: Mounting
    frames: int = 15
    votes: Counter[str] = field(default_factory=Counter)
    seen: int = 0
    verdict: str | None = None  # "ok", "wrong: ...", "unsure"

    def offer(self, raw: np.ndarray) -> str | None:
        """Feed one raw frame; returns the verdict once, when it is reached."""
        if self.verdict is not None:
            return None
        self.seen += 1
        side = sky_side(upright(raw, self.mounting))
        if side is not None:
            self.votes[side] += 1
        if self.seen < self.frames:
            return None
        total = sum(self.votes.values())
        if total < self.frames // 3:
            self.verdict = "unsure"
        else:
            side, n = self.votes.most_common(1)[0]
            if side == "top" or n < 0.6 * total:
                self.verdict = "ok" if side == "top" else "unsure"
            else:
                self.verdict = (
                    f"wrong: with mounting={self.mounting.value} the sky is on the {side} in "
                    f"{n} of {self.seen} frames ({_FIX[side]}; check the camera's mounting)"
                )
        return self.verdict
