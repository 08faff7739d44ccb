"""`swarmdock replay` on a recorded video with a per-frame truth: every frame through both
detectors and the filter, in order, and the figures against the truth."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import cv2
import pytest

from swarmdock.sim.render import Renderer
from swarmdock.tools.errors import ToolError
from swarmdock.tools.replay import read_truth

from .test_perception import scene


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    d = tmp_path_factory.mktemp("rec")
    video, truth = d / "approach.avi", d / "truth.csv"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (640, 480))
    r = Renderer(seed=4)
    rows = []
    for i in range(30):
        # 6 empty frames (the cap out of view, behind the camera), then an approach
        world = scene([(-3.0, 0.0)] if i < 6 else [(3.0 - 0.04 * i, 0.15 - 0.004 * i)])
        out = r.render(world)
        writer.write(out.raw)
        gt = out.truths[0] if out.truths else None
        rows.append(
            {
                "frame_index": i,
                "visible": int(gt is not None),
                "ex": gt.centre_norm[0] if gt else "",
                "ey": gt.centre_norm[1] if gt else "",
                "note": "rendered",  # other columns are ignored
            }
        )
    writer.release()
    with truth.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return video, truth


def test_replay_gives_every_frame_and_figures_against_the_truth(
    recording: tuple[Path, Path],
) -> None:
    video, truth = recording
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "swarmdock.tools",
            "replay",
            str(video),
            "--mounting",
            "cw90",
            "--truth",
            str(truth),
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    frames = doc["frames"]
    assert [f["frame"] for f in frames] == list(range(30))  # every frame, in order
    assert {"track_valid", "ex", "ey", "hue", "nn"} <= set(frames[0])
    assert not any(f["track_valid"] for f in frames[:6])  # nothing in view: never valid
    assert frames[-1]["track_valid"] and frames[-1]["ex"] is not None
    fig = doc["figures"]
    assert (fig["visible_frames"], fig["empty_frames"]) == (24, 6)
    assert fig["hue"]["found_visible"] >= 20 and fig["hue"]["rmse_ex"] < 0.05
    assert fig["fused"]["claimed_while_empty"] == 0
    assert fig["fused"]["rmse_ex"] < 0.08
    assert fig["fused"]["acquire_s"] is not None and fig["fused"]["acquire_s"] <= 1.0


def test_a_bad_truth_file_is_refused_with_the_reason(tmp_path: Path) -> None:
    bad = tmp_path / "t.csv"
    bad.write_text("frame,visible\n0,1\n")
    with pytest.raises(ToolError, match="missing column"):
        read_truth(bad)
    bad.write_text("frame_index,visible,ex,ey\n0,1,left,0\n")
    with pytest.raises(ToolError, match=r"t\.csv:2"):
        read_truth(bad)
    out = subprocess.run(
        [sys.executable, "-m", "swarmdock.tools", "replay", str(tmp_path / "none.avi")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 2 and "cannot open as a video" in out.stderr
