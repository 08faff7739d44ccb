"""``swarmdock replay --imu``'s check of the IMU log's signs against a recording's detections
(the check itself: :mod:`swarmdock.services.fusion.imu_signs`, which the fusion service also
runs live, in its status)."""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import Any, Protocol

from swarmdock.services.fusion.config import FusionSettings
from swarmdock.services.fusion.filter import AttitudeHistory
from swarmdock.services.fusion.imu_signs import judge, pair_offsets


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
    """On the consecutive frames where one detector (the one with more such pairs, the network
    on a tie) found the cap, :func:`~swarmdock.services.fusion.imu_signs.judge`'s verdict, with
    the detector used. ``frames``: replay entries; ``fusion``: the camera's calibration."""
    settings = fusion or FusionSettings()
    geometry = settings.geometry()
    span_s = len(frames) / fps if fps > 0 else 0.0
    hist = AttitudeHistory(keep_s=span_s + 10.0)
    for row in imu:
        hist.add(int(round(row.time_s * 1e9)) + 1, row.roll_rad, row.pitch_rad, row.yaw_rate_radps)

    def t_ns(frame: dict[str, Any]) -> int:
        return int(round(frame["frame"] / fps * 1e9))

    pairs = {s: _frame_pairs(frames, s) for s in ("nn", "hue")}
    source = max(("nn", "hue"), key=lambda s: (len(pairs[s]), s == "nn"))
    offsets = []
    for fa, fb in pairs[source]:
        att_a, att_b = hist.camera_attitude(t_ns(fa), 0.0), hist.camera_attitude(t_ns(fb), 0.0)
        turn = hist.yaw_change(t_ns(fa), t_ns(fb))
        if att_a is None or att_b is None or turn is None:
            continue
        a, b = fa[source], fb[source]
        offsets.append(
            pair_offsets((a["ex"], a["ey"]), (b["ex"], b["ey"]), att_a, att_b, turn, geometry)
        )
    return {"detector": source, **judge(offsets)}


def _frame_pairs(
    frames: Sequence[dict[str, Any]], source: str
) -> list[tuple[dict[str, Any], dict[str, Any]]]:
    """The consecutive frames both of which ``source`` found the cap in."""
    return [
        (a, b)
        for a, b in itertools.pairwise(frames)
        if b["frame"] == a["frame"] + 1 and a.get(source) and b.get(source)
    ]
