"""The harbour camera: the third renderer, for evaluation only (cross-domain for every detector)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from swarmdock.schemas import messages as m
from swarmdock.sim import harbour, lake
from swarmdock.sim.harbour import HarbourCamera, render_harbour
from swarmdock.tools import dataset


def _red_share(img: np.ndarray, b: harbour.HarbourBox) -> float:
    crop = img[int(b.y_min) : int(math.ceil(b.y_max)), int(b.x_min) : int(math.ceil(b.x_max))]
    hsv = cv2.cvtColor(crop, cv2.COLOR_BGR2HSV).reshape(-1, 3)
    red = ((hsv[:, 0] <= 14) | (hsv[:, 0] >= 166)) & (hsv[:, 1] >= 60)
    return float(red.mean())


def test_harbour_caps_are_red_inside_their_boxes_after_the_lens_distorts_them() -> None:
    rng = np.random.default_rng(5)
    shares = []
    for k in range(10):
        # caps near the frame's edge, where the barrel distortion moves them most
        cam = HarbourCamera(640, 480, 380.0, 0.5, math.radians(10), 0.0)
        img, boxes = render_harbour(rng, camera=cam, n_caps=0, caps=[(2.5, 0.55 * (-1) ** k)])
        assert img.shape == (480, 640, 3) and img.dtype == np.uint8
        for b in boxes:
            assert 0 <= b.x_min < b.x_max <= 640 and 0 <= b.y_min < b.y_max <= 480
            assert b.distance_m == 2.5
            shares.append(_red_share(img, b))
    assert len(shares) >= 8  # a cap at 2.5 m in view is labelled unless something covers it
    assert float(np.median(shares)) > 0.3  # and its box is on it (red), not beside it


def test_a_cap_cut_by_the_frames_edge_close_up_is_labelled_where_it_is_in_view() -> None:
    # close up at the edge, part of the cap lies beyond the frame (and the strong barrel's
    # fold), where the box's edge has no inverse; until stop 48 it went unlabelled (4 of 10
    # here), so a replay counted the detector that found it as a false track
    rng = np.random.default_rng(5)
    boxes, shares = [], []
    for k in range(10):
        cam = HarbourCamera(640, 480, 380.0, 0.5, math.radians(10), 0.0)
        img, found = render_harbour(rng, camera=cam, n_caps=0, caps=[(0.8, 0.6 * (-1) ** k)])
        assert len(found) == 1
        b = found[0]
        assert 0 <= b.x_min < b.x_max <= 640 and 0 <= b.y_min < b.y_max <= 480
        assert (b.x_max < 160) if k % 2 else (b.x_min > 480)  # on the side it is on
        boxes.append(b)
        shares.append(_red_share(img, b))
    assert sum(b.x_min == 0 or b.x_max == 640 for b in boxes) >= 5  # most of them cut
    assert float(np.median(shares)) > 0.3  # on the cap (red), not beside it


def test_a_seed_renders_the_same_frame_and_the_renderer_shares_no_code_with_the_lake() -> None:
    a, boxes_a = render_harbour(np.random.default_rng(77))
    b, boxes_b = render_harbour(np.random.default_rng(77))
    assert np.array_equal(a, b) and boxes_a == boxes_b
    src = Path(harbour.__file__).read_text()
    assert "swarmdock.sim.lake" not in src and "swarmdock.sim.render" not in src
    assert "harbour" not in Path(lake.__file__).read_text()


def test_harbour_sets_are_cross_domain_and_its_videos_replay(tmp_path: Path) -> None:
    out = tmp_path / "harbour"
    dataset.write(out, 6, 31, "voc", progress=False, source="harbour")
    info = json.loads((out / dataset.INFO_FILE).read_text())
    assert info["source"] == "harbour"
    cmd = [sys.executable, "-m", "swarmdock.tools", "eval-detector", "--detector", "hue"]
    doc = json.loads(
        subprocess.run(
            [*cmd, "--dataset", str(out), "--json"], capture_output=True, text=True, check=True
        ).stdout
    )
    assert (doc["domain"], doc["source"]) == ("cross-domain", "harbour")
    from swarmdock.tools.replay import read_truth, replay

    video, truth_csv = dataset.write_lake_video(
        tmp_path / "v", 24, 4, progress=False, source="harbour"
    )
    truth = read_truth(truth_csv)
    visible = [k for k, t in truth.items() if t.visible]
    assert visible and visible[0] > 0 and visible[-1] < 23
    frames, _, _ = replay(video, mounting=m.Mounting.UPRIGHT, progress=False)
    assert [f["frame"] for f in frames] == list(range(24))


@pytest.mark.parametrize("source", ["harbour", "lake"])
def test_a_videos_imu_log_moves_the_cap_as_the_renderer_drew_it(
    tmp_path: Path, source: str
) -> None:
    """The IMU log and calibration written beside a video agree with its truth (the cap moves
    across the image by the logged turn), and `replay --imu --config` uses them."""
    from swarmdock.runtime.settings import load
    from swarmdock.services.fusion.config import FusionSettings
    from swarmdock.services.fusion.filter import AttitudeHistory
    from swarmdock.tools.errors import ToolError
    from swarmdock.tools.replay import read_imu, read_truth

    d = tmp_path / "v"
    video, truth_csv = dataset.write_lake_video(d, 24, 4, progress=False, source=source)
    truth = read_truth(truth_csv)
    settings = load(FusionSettings, file=d / "vehicle.toml", environ={}, service="fusion")
    filt_geo = settings.geometry()
    hist = AttitudeHistory(keep_s=10.0)
    for row in read_imu(d / "imu.csv"):
        hist.add(int(row.time_s * 1e9), row.roll_rad, row.pitch_rad, row.yaw_rate_radps)
    checked = 0
    for k in range(1, 24):
        a, b = truth.get(k - 1), truth.get(k)
        turn = hist.yaw_change((k - 1) * 100_000_000, k * 100_000_000)
        if not (a and b and a.visible and b.visible) or turn is None or abs(turn) < 0.02:
            continue
        ex, _ = filt_geo.turned(a.ex, a.ey, turn)
        # the turn explains the cap's move (the rest: the approach, the waves' pitch and roll)
        assert abs(ex - b.ex) < 0.25 * abs(a.ex - b.ex), (k, a, b, ex)
        checked += 1
    assert checked >= 3
    # the logged roll has the twin's sign (the fusion undoes it): levelled by the logged
    # attitude, the cap wanders less between frames without a turn than with the roll's sign
    # turned (as the lake camera's videos logged it before stop 55)
    from swarmdock.services.fusion.filter import level

    def wander(sign: float) -> float:
        total = 0.0
        for k in range(1, 24):
            a, b = truth.get(k - 1), truth.get(k)
            turn = hist.yaw_change((k - 1) * 100_000_000, k * 100_000_000)
            if not (a and b and a.visible and b.visible) or turn is None or abs(turn) > 0.003:
                continue
            ends = []
            for t, at in ((k - 1, a), (k, b)):
                att = hist.camera_attitude(t * 100_000_000, 0.0)
                assert att is not None
                ends.append(
                    level(
                        at.ex,
                        at.ey,
                        att[0],
                        sign * att[1],
                        focal_px=settings.focal_px,
                        up_width_px=settings.up_width_px,
                        up_height_px=settings.up_height_px,
                    )[0]
                )
            total += abs(ends[1] - ends[0])
        return total

    assert wander(1.0) < wander(-1.0)
    out = subprocess.run(
        [
            *(sys.executable, "-m", "swarmdock.tools", "replay", str(video)),
            *("--mounting", "upright", "--truth", str(truth_csv), "--json"),
            *("--imu", str(d / "imu.csv"), "--config", str(d / "vehicle.toml")),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    counts = doc["fusion"]
    assert counts["yaw_compensated"] >= 20 and counts["pitch_compensated"] > 0
    # and it checked the log's signs: as written they blame no axis, and no warning is said
    assert doc["imu_check"]["verdict"].startswith(("ok", "too few frames")), doc["imu_check"]
    assert "looks turned" not in out.stderr
    bad = tmp_path / "imu.csv"
    bad.write_text("time_s,roll_rad,pitch_rad,yaw_rate_radps\n0.1,0,0,0\n0.0,0,0,0\n")
    with pytest.raises(ToolError, match=r"imu\.csv:3: time_s goes back"):
        read_imu(bad)
    bad.write_text("time_s,roll_rad,pitch_rad\n0.1,0,0\n")
    with pytest.raises(ToolError, match=r"missing column.*yaw_rate_radps"):
        read_imu(bad)
    refused = subprocess.run(
        [*(sys.executable, "-m", "swarmdock.tools", "replay", str(video), "--imu", str(bad))],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert refused.returncode == 2 and "yaw_rate_radps" in refused.stderr
