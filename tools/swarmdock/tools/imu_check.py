"""Does the IMU's log explain what the camera saw? A check of its signs on a recording.

The fusion undoes the waves' pitch and roll and follows the aPad's turns with the IMU (the
fusion service's ``pitch_compensation``, ``roll_compensation``, ``yaw_compensation``), in the
twin's signs (README, "From the simulator to the real aPad"). A board that reports one of them
the other way round makes the fusion double that motion instead of undoing it, and nothing else
says so. Here each pair of consecutive frames where a detector found the cap gives a
prediction: the first frame's detection levelled by the logged attitude and turned by the
logged turn should land where the second frame's, levelled, is. How far it lands off (px a
frame, each pair's distance clipped at a tenth of the image's width: a detector that jumps to
another object counts no more than that) is measured with the log as it is, with each of its
three signs turned, and without the IMU. The cap's own motion (the approach) is in every
variant alike. An axis whose turned sign lands within a tenth of the log as it is (the
recording hardly rolls, or never turns) cannot show its sign, and the verdict says so.

Pure: replay frames (``swarmdock replay``'s entries) and IMU rows in, a dict out.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from typing import Any, Protocol

from swarmdock.services.fusion.config import FusionSettings
from swarmdock.services.fusion.filter import AttitudeHistory, level

#: pairs of frames a verdict needs
MIN_PAIRS = 8
#: a variant that lands this much closer than the log as it is: the log's sign is wrong there
BETTER_BY = 0.8
#: each pair's distance is clipped at this share of the image's width
CLIP = 0.1
#: a turned sign that lands less than this much further off than the log as it is: the
#: recording cannot tell that axis's sign
CONFIRMED_BY = 1.1

#: (name, pitch sign, roll sign, yaw sign, use the IMU)
VARIANTS: tuple[tuple[str, float, float, float, bool], ...] = (
    ("as logged", 1.0, 1.0, 1.0, True),
    ("pitch turned", -1.0, 1.0, 1.0, True),
    ("roll turned", 1.0, -1.0, 1.0, True),
    ("yaw rate turned", 1.0, 1.0, -1.0, True),
    ("without the IMU", 0.0, 0.0, 0.0, False),
)


class ImuSample(Protocol):
    """One row of the IMU's log (``swarmdock.tools.replay.ImuRow``)."""

    @property
    def time_s(self) -> float: ...
    @property
    def roll_rad(self) -> float: ...
    @property
    def pitch_rad(self) -> float: ...
    @property
    def yaw_rate_radps(self) -> float: ...


def imu_check(
    frames: Sequence[dict[str, Any]],
    imu: Sequence[ImuSample],
    fps: float,
    *,
    fusion: FusionSettings | None = None,
) -> dict[str, Any]:
    """Per variant of the log, how far (px a frame) the levelled, turned detection of each
    frame lands from the next frame's; the detector used (the one with more pairs, the network
    on a tie) and a verdict: ``ok``, ``too few frames``, or what looks wrong."""
    settings = fusion or FusionSettings()
    geometry = settings.geometry()
    span_s = len(frames) / fps if fps > 0 else 0.0
    hist = AttitudeHistory(keep_s=span_s + 10.0)
    for row in imu:
        hist.add(int(round(row.time_s * 1e9)) + 1, row.roll_rad, row.pitch_rad, row.yaw_rate_radps)
    half_w, half_h = settings.up_width_px / 2.0, settings.up_height_px / 2.0
    clip_px = CLIP * settings.up_width_px

    def t_ns(frame: dict[str, Any]) -> int:
        return int(round(frame["frame"] / fps * 1e9))

    pairs = {s: _frame_pairs(frames, s) for s in ("nn", "hue")}
    source = max(("nn", "hue"), key=lambda s: (len(pairs[s]), s == "nn"))
    used = []
    for fa, fb in pairs[source]:
        att_a, att_b = hist.camera_attitude(t_ns(fa), 0.0), hist.camera_attitude(t_ns(fb), 0.0)
        turn = hist.yaw_change(t_ns(fa), t_ns(fb))
        if att_a is None or att_b is None or turn is None:
            continue
        used.append((fa[source], fb[source], att_a, att_b, turn))
    out: dict[str, Any] = {"detector": source, "pairs": len(used), "wander_px": {}}
    if len(used) < MIN_PAIRS:
        out["verdict"] = "too few frames"
        return out
    for name, sp, sr, sy, with_imu in VARIANTS:
        off = []
        for da, db, att_a, att_b, turn in used:
            a = (da["ex"], da["ey"])
            b = (db["ex"], db["ey"])
            if with_imu:
                kw = {
                    "focal_px": settings.focal_px,
                    "up_width_px": settings.up_width_px,
                    "up_height_px": settings.up_height_px,
                }
                a = level(*a, sp * att_a[0], sr * att_a[1], **kw)
                b = level(*b, sp * att_b[0], sr * att_b[1], **kw)
                a = geometry.turned(*a, sy * turn)
            off.append(min(clip_px, math.hypot((b[0] - a[0]) * half_w, (b[1] - a[1]) * half_h)))
        out["wander_px"][name] = round(sum(off) / len(off), 3)
    w = out["wander_px"]
    logged = w["as logged"]
    ratios = {
        name.removesuffix(" turned"): w[name] / logged if logged > 0 else 1.0
        for name, *_ in VARIANTS[1:4]
    }
    out["confirmed"] = {axis: r > CONFIRMED_BY for axis, r in ratios.items()}
    wrong = [
        name
        for name, *_ in VARIANTS[1:4]
        if w[name] < BETTER_BY * logged  # a turned sign explains the motion better
    ]
    untold = [axis for axis, r in ratios.items() if BETTER_BY <= r <= CONFIRMED_BY]
    if wrong:
        out["verdict"] = (
            f"the IMU's {' and '.join(n.removesuffix(' turned') for n in wrong)} "
            f"{'looks' if len(wrong) == 1 else 'look'} turned: "
            f"the detections land {min(w[n] for n in wrong):.2f} px a frame off with "
            f"{'it' if len(wrong) == 1 else 'them'} turned against {logged:.2f} as logged"
        )
    elif w["without the IMU"] < BETTER_BY * logged:
        out["verdict"] = (
            f"the IMU's log does not explain the detections' motion ({logged:.2f} px a frame "
            f"with it, {w['without the IMU']:.2f} without): its times, the camera's "
            "calibration (focal_px, camera_tilt_rad) or its signs"
        )
    else:
        out["verdict"] = "ok"
        if untold:
            out["verdict"] += (
                f" (this recording cannot tell the {' or the '.join(untold)}'s sign: it moves "
                "too little on it)"
            )
    return out


def _frame_pairs(
    frames: Sequence[dict[str, Any]], source: str
) -> list[tuple[dict[str, Any], dict[str, Any]]]:
    """The consecutive frames both of which ``source`` found the cap in, as the pairs above."""
    return [
        (a, b)
        for a, b in itertools.pairwise(frames)
        if b["frame"] == a["frame"] + 1 and a.get(source) and b.get(source)
    ]
