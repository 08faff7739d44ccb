"""`swarmdock eval-tracking`: sequences made from stills, through the real detectors and fusion."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from swarmdock.edge.mounting import to_raw
from swarmdock.schemas import imaging
from swarmdock.schemas.messages import Mounting, WaterCondition
from swarmdock.tools import dataset, eval_tracking
from swarmdock.tools.dataset import Box
from swarmdock.tools.replay import ReplayDetectors


def _red_centre(raw: np.ndarray) -> tuple[float, float]:
    """The red disk's centroid (raw pixels, continuous: pixel k spans [k, k + 1))."""
    b, g, r = (raw[:, :, i].astype(np.float64) for i in range(3))
    weight = np.clip(r - (b + g) / 2 - 60, 0, None)
    ys, xs = np.mgrid[: raw.shape[0], : raw.shape[1]]
    total = weight.sum()
    return float((weight * (xs + 0.5)).sum() / total), float((weight * (ys + 0.5)).sum() / total)


@pytest.mark.parametrize("mounting", [Mounting.UPRIGHT, Mounting.CW90])
def test_the_moved_truth_follows_the_moved_image(mounting: Mounting) -> None:
    """Each frame's box sits where the frame's warp put the cap: the red disk's centroid in the
    frame (measured, not computed) within 0.1 px of the moved box's centre, in 12 frames of a
    camera that bobs, sways and rolls; for an upright and a sideways still."""
    up = np.full((480, 640, 3), (120, 110, 90), np.uint8)
    cx, cy, r = 430.0, 300.0, 14
    # drawn at 16x sub-pixel precision: the disk's centre is (cx, cy) in continuous pixels
    cv2.circle(
        up, (int((cx - 0.5) * 16), int((cy - 0.5) * 16)), r * 16, (30, 30, 220), -1, cv2.LINE_AA, 4
    )
    raw = to_raw(up, mounting)
    rh, rw = raw.shape[:2]
    ub = (cx - r, cy - r, cx + r, cy + r)
    rb = imaging.upright_box_to_raw_px(ub, rw, rh, mounting)
    box = Box(*rb)
    assert abs(_red_centre(raw)[0] - (rb[0] + rb[2]) / 2) < 0.3  # the measure itself
    rng = np.random.default_rng(5)
    moved_far = 0.0
    for frame, (moved,) in eval_tracking.sequence(
        raw, [box], mounting, frames=12, fps=10.0, rng=rng, noise_std=0.0, jpeg_quality=None
    ):
        mx, my = _red_centre(frame)
        bx, by = (moved.x_min + moved.x_max) / 2, (moved.y_min + moved.y_max) / 2
        assert abs(mx - bx) < 0.1 and abs(my - by) < 0.1, (mx, my, bx, by)
        moved_far = max(moved_far, abs(bx - (rb[0] + rb[2]) / 2) + abs(by - (rb[1] + rb[3]) / 2))
    assert moved_far > 2.0  # the camera did move the cap


def test_a_set_of_stills_through_the_chain(tmp_path: Path) -> None:
    """Lake-camera stills (in-domain) through both detectors and the fusion: every still gets
    its sequence, the kinds add up, and the caps the detectors see make valid tracks on them."""
    root = tmp_path / "lake"
    assert (
        dataset.entry(["--source", "lake", "--out", str(root), "--count", "12", "--seed", "4242"])
        == 0
    )

    res = eval_tracking.evaluate_set(
        root,
        ReplayDetectors(),
        Mounting.UPRIGHT,
        # 3 frames in a row make a track in turbulent water
        eval_tracking.Sequences(frames=12, seed=1, condition=WaterCondition.TURBULENT),
        within_s=2.0,
        limit=None,
        progress=False,
    )
    stills = res["per_still"]
    assert len(stills) == res["stills"] == 12
    assert res["empty_stills"] + res["cap_stills"] + res["difficult_only_stills"] == 12
    assert all(s["frames"] == 12 for s in stills)
    caps = [s for s in stills if s["kind"] == "cap"]
    assert caps and res["domain"] == "in-domain"
    # where the network found the cap in most frames, the track became valid on it
    seen = [s for s in caps if s["nn_on_cap"] >= 9]
    assert seen
    assert all(s["valid_on_cap"] > 0 and s["acquire_s"] is not None for s in seen)
    assert res["acquired"]["count"] == sum(1 for s in caps if s["acquire_s"] is not None)


def test_bad_arguments_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert eval_tracking.entry(["--dataset", str(tmp_path)]) == 2
    assert "neither a VOC" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        eval_tracking.entry(["--dataset", str(tmp_path), "--frames", "1"])
    assert exc.value.code == 2


def test_json_is_one_object(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    root = tmp_path / "twin"
    assert dataset.entry(["--out", str(root), "--count", "3", "--seed", "11"]) == 0
    capsys.readouterr()
    videos = tmp_path / "videos"
    argv = ["--dataset", str(root), "--frames", "4", "--json", "--videos", str(videos)]
    assert eval_tracking.entry(argv) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["stills"] == 3 and doc["mounting"] == "cw90" and len(doc["per_still"]) == 3
    # each sequence written as `replay` reads a recording: its frames, and its truth per frame
    from swarmdock.tools.replay import read_truth, replay

    for still in doc["per_still"]:
        out = videos / "twin" / Path(still["image"]).stem
        truth = read_truth(out / "truth.csv")
        assert sorted(truth) == [0, 1, 2, 3]
        assert all(t.visible == (still["kind"] == "cap") for t in truth.values())
        frames, fps, _ = replay(out / "approach.avi", mounting=Mounting.CW90, progress=False)
        assert len(frames) == 4 and fps == 10.0
