"""Does the IMU's log explain what the camera saw? Its signs checked against the detections.

The fusion undoes the waves' pitch and roll and follows the aPad's turns with the IMU
(``pitch_compensation``, ``roll_compensation``, ``yaw_compensation``), in the twin's signs
(README, "From the simulator to the real aPad"). A board that reports one of them the other way
round makes the fusion double that motion instead of undoing it, and nothing else says so.
Each pair of consecutive frames where a detector found the cap gives a prediction: the first
frame's detection levelled by the attitude at its capture and turned by the aPad's turn since
should land where the second frame's, levelled, is. How far it lands off (px, each pair clipped
at a tenth of the image's width: a detector that jumps to another object counts no more than
that) is measured with the log as it is, with each of its three signs turned, and without the
IMU; the cap's own motion (the approach) is in every variant alike. Each axis is judged on the
pairs where turning its sign moves the landing by a pixel or more (a roll of a tenth of a
degree tells nothing). A turned sign that lands at least a fifth closer is named; an axis
whose turned sign lands within a tenth of the log as it is (the camera hardly rolls, the aPad
never turns) cannot show its sign, and the verdict says so.

Pure: :class:`ImuSignCheck`, which the fusion service runs on its live detections (its
status' ``imu_check``) and ``swarmdock replay --imu`` on a recording's, through the same
:class:`~swarmdock.services.fusion.cycle.FusionCycler`.
"""

from __future__ import annotations

import collections
import math
from collections.abc import Callable
from typing import Any, NamedTuple

from swarmdock.services.fusion.filter import CameraGeometry, level

#: pairs of frames a verdict needs
MIN_PAIRS = 8
#: a turned sign that lands this much closer than the log as it is: that sign is wrong
BETTER_BY = 0.8
#: a turned sign that lands less than this much further off: the recording cannot tell
CONFIRMED_BY = 1.1
#: each pair's distance is clipped at this share of the image's width
CLIP = 0.1
#: the running check judges again after this many new pairs
REPORT_EVERY = 10
#: an axis is judged on the pairs where turning its sign moves the landing this far (px)
INFORMATIVE_PX = 1.0

#: (name, pitch sign, roll sign, yaw sign, use the IMU)
VARIANTS: tuple[tuple[str, float, float, float, bool], ...] = (
    ("as logged", 1.0, 1.0, 1.0, True),
    ("pitch turned", -1.0, 1.0, 1.0, True),
    ("roll turned", 1.0, -1.0, 1.0, True),
    ("yaw rate turned", 1.0, 1.0, -1.0, True),
    ("without the IMU", 0.0, 0.0, 0.0, False),
)

Point = tuple[float, float]
Attitude = tuple[float, float]  # the camera's (pitch, roll), as AttitudeHistory gives it


class PairOffsets(NamedTuple):
    """One pair of frames: how far (px, clipped) the first detection, levelled and turned,
    lands from the second's for each of :data:`VARIANTS` (``off``), and how far turning each
    axis's sign moves that landing (``influence``: pitch, roll, yaw rate; px): a pair where an
    axis hardly moved tells nothing about its sign."""

    off: tuple[float, ...]
    influence: tuple[float, float, float]


def pair_offsets(
    a: Point, b: Point, att_a: Attitude, att_b: Attitude, turn_rad: float, g: CameraGeometry
) -> PairOffsets:
    """:class:`PairOffsets` of detection ``a`` (ex, ey) and the next frame's ``b``."""
    hw, hh = g.up_width_px / 2.0, g.up_height_px / 2.0
    clip_px = CLIP * g.up_width_px
    kw = {"focal_px": g.focal_px, "up_width_px": g.up_width_px, "up_height_px": g.up_height_px}
    off, miss = [], []
    for _, sp, sr, sy, with_imu in VARIANTS:
        pa, pb = a, b
        if with_imu:
            pa = level(*a, sp * att_a[0], sr * att_a[1], **kw)
            pb = level(*b, sp * att_b[0], sr * att_b[1], **kw)
            pa = g.turned(*pa, sy * turn_rad)
        dx, dy = (pb[0] - pa[0]) * hw, (pb[1] - pa[1]) * hh
        miss.append((dx, dy))
        off.append(min(clip_px, math.hypot(dx, dy)))
    (x0, y0), turned = miss[0], miss[1:4]
    influence = tuple(math.hypot(x - x0, y - y0) for x, y in turned)
    return PairOffsets(tuple(off), (influence[0], influence[1], influence[2]))


def judge(pairs: list[PairOffsets]) -> dict[str, Any]:
    """The verdict on pairs' :class:`PairOffsets`: each variant's mean over them
    (``wander_px``); per axis, the turned sign against the log as it is on the pairs where
    that axis moved the landing by at least :data:`INFORMATIVE_PX` (all of them when those are
    too few), which axes that confirms; and ``ok`` (with the axes it cannot tell), ``too few
    frames``, or what looks wrong."""
    out: dict[str, Any] = {"pairs": len(pairs), "wander_px": {}}
    if len(pairs) < MIN_PAIRS:
        out["verdict"] = out["kind"] = "too few frames"
        return out
    w = out["wander_px"]
    for k, (name, *_) in enumerate(VARIANTS):
        w[name] = round(sum(p.off[k] for p in pairs) / len(pairs), 3)
    logged = w["as logged"]
    axes: dict[str, tuple[float, float, int]] = {}  # axis: turned, as logged, pairs used
    for i, (name, *_) in enumerate(VARIANTS[1:4]):
        told = [p for p in pairs if p.influence[i] >= INFORMATIVE_PX]
        used = told if len(told) >= MIN_PAIRS else pairs
        axes[name.removesuffix(" turned")] = (
            sum(p.off[i + 1] for p in used) / len(used),
            sum(p.off[0] for p in used) / len(used),
            len(told),
        )
    ratios = {axis: t / lg if lg > 0 else 1.0 for axis, (t, lg, _) in axes.items()}
    out["informative_pairs"] = {axis: n for axis, (_, _, n) in axes.items()}
    out["confirmed"] = {axis: r > CONFIRMED_BY for axis, r in ratios.items()}
    wrong = [axis for axis, r in ratios.items() if r < BETTER_BY]
    untold = [axis for axis, r in ratios.items() if BETTER_BY <= r <= CONFIRMED_BY]
    if wrong:
        worst = min(wrong, key=lambda axis: ratios[axis])
        turned, as_logged, _ = axes[worst]
        out["kind"] = f"turned: {', '.join(wrong)}"
        out["verdict"] = (
            f"the IMU's {' and '.join(wrong)} {'looks' if len(wrong) == 1 else 'look'} turned: "
            f"the detections land {turned:.2f} px a frame off with the {worst}'s sign turned "
            f"against {as_logged:.2f} as logged"
        )
    elif w["without the IMU"] < BETTER_BY * logged:
        out["kind"] = "unexplained"
        out["verdict"] = (
            f"the IMU's log does not explain the detections' motion ({logged:.2f} px a frame "
            f"with it, {w['without the IMU']:.2f} without): its times, the camera's "
            "calibration (focal_px, camera_tilt_rad) or its signs"
        )
    else:
        out["verdict"] = out["kind"] = "ok"
        if untold:
            out["verdict"] += (
                f" (this recording cannot tell the {' or the '.join(untold)}'s sign: it moves "
                "too little on it)"
            )
    return out


def is_bad(kind: str) -> bool:
    """A verdict ``kind`` that blames the IMU (a turned sign, or motion it does not explain)."""
    return kind.startswith("turned") or kind == "unexplained"


class VerdictNews:
    """What a running service logs of its check: a warning when the verdict turns bad or
    blames other axes, a line when it is ok again, and nothing while it stays the same kind.
    The check is judged again every few pairs and each judgement's figures differ, so a line
    per new verdict text was a warning every second."""

    def __init__(self) -> None:
        self.kind = ""

    def update(self, report: dict[str, Any]) -> tuple[bool, str] | None:
        """(a warning?, the line) when ``report``'s kind differs from the last one's."""
        kind = str(report.get("kind", ""))
        was, self.kind = self.kind, kind
        if kind == was:
            return None
        if is_bad(kind):
            return True, f"IMU check: {report['verdict']} (fix the board's signs: README)"
        if kind == "ok" and is_bad(was):
            return False, f"IMU check: {report['verdict']} again"
        return None


class ImuSignCheck:
    """The same check on a running service's detections: each source's last detection with
    the attitude at its capture, paired with its next one when that is the next frame's, over
    the last ``window`` pairs of the source with the most."""

    def __init__(self, geometry: CameraGeometry, *, window: int = 300) -> None:
        self.geometry = geometry
        self._last: dict[str, tuple[int, Point, Attitude]] = {}
        self._pairs: dict[str, collections.deque[PairOffsets]] = {}
        self.window = window
        #: pairs added so far, and the report as of ``_reported_at`` of them (judged again
        #: every ``REPORT_EVERY`` pairs, not on every status update)
        self.added = 0
        self._reported_at = -1
        self._report: dict[str, Any] = {}
        #: the longest gap between two captures that are consecutive frames (ns): set from
        #: the camera's observed frame period by the caller
        self.max_gap_ns = 150_000_000

    def add(
        self,
        source: str,
        capture_ns: int,
        ex: float,
        ey: float,
        att: Attitude | None,
        turn: Callable[[int, int], float | None],
    ) -> None:
        """One detection (found) with the camera's attitude at its capture (None: not known)
        and ``turn(t0_ns, t1_ns)``: the aPad's turn between two capture times, or None."""
        if att is None:
            self._last.pop(source, None)
            return
        last = self._last.get(source)
        self._last[source] = (capture_ns, (ex, ey), att)
        if last is None or not 0 < capture_ns - last[0] <= self.max_gap_ns:
            return
        turn_rad = turn(last[0], capture_ns)
        if turn_rad is None:
            return
        pairs = self._pairs.setdefault(source, collections.deque(maxlen=self.window))
        pairs.append(pair_offsets(last[1], (ex, ey), last[2], att, turn_rad, self.geometry))
        self.added += 1

    def forget(self, source: str | None = None) -> None:
        """The source's next detection does not follow its last (a frame without the cap);
        None: every source's (detections went unchecked)."""
        if source is None:
            self._last.clear()
        else:
            self._last.pop(source, None)

    def report(self, *, fresh: bool = False) -> dict[str, Any]:
        """:func:`judge` on the source with the most pairs (the network on a tie), with it;
        judged again once ``REPORT_EVERY`` pairs came since the last time (``fresh``: now)."""
        recent = self._reported_at >= 0 and self.added - self._reported_at < REPORT_EVERY
        if recent and not (fresh and self.added != self._reported_at):
            return self._report
        self._reported_at = self.added
        if not self._pairs:
            self._report = {"detector": None, **judge([])}
        else:
            source = max(self._pairs, key=lambda s: (len(self._pairs[s]), s == "nn"))
            self._report = {"detector": source, **judge(list(self._pairs[source]))}
        return self._report
