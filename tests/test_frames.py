"""``swarmdock frames``: a recording's frames as a VOC set, pre-labelled by the shipped network,
read back by our reader and by ``eval-detector`` (a real video file, real onnxruntime)."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import cv2
import pytest

from swarmdock.tools import dataset
from swarmdock.tools.evaluate import centre_hits

from .conftest import swarmdock_cli


def frames(*args: str) -> subprocess.CompletedProcess[str]:
    return swarmdock_cli("frames", *args, timeout_s=120)


@pytest.fixture
def recording(tmp_path: Path) -> tuple[Path, list[list[dataset.Box]]]:
    """Twelve camera-twin frames (sideways, cw90) as a video, and each frame's caps."""
    path = tmp_path / "approach.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (640, 480))
    assert writer.isOpened()
    truth = []
    for raw, boxes, _q in dataset.generate(12, 7373, progress=False):
        writer.write(raw)
        truth.append(boxes)
    writer.release()
    return path, truth


def test_a_recording_becomes_a_prelabelled_set_the_tools_read(
    recording: tuple[Path, list[list[dataset.Box]]], tmp_path: Path
) -> None:
    video, truth = recording
    out = tmp_path / "to_label"
    r = frames(str(video), "--out", str(out), "--every", "2", "--mounting", "cw90", "--quiet")
    assert r.returncode == 0, r.stderr
    assert "wrote 6 frames (voc)" in r.stderr and "pre-labelled by the network" in r.stderr
    samples = dataset.read(out)
    assert [s.image_path.name for s in samples] == [
        f"approach_{k:06d}.jpg" for k in range(0, 12, 2)
    ]
    assert dataset.info(out)["source"] == "recording" and dataset.info(out)["mounting"] == "cw90"
    # the pre-labels are the network's boxes: on the caps it can see, and nowhere else
    found = 0
    for s, caps in zip(samples, truth[::2], strict=True):
        assert cv2.imread(str(s.image_path)).shape == (480, 640, 3)
        for b in s.boxes:
            assert any(centre_hits((b.x_min, b.y_min, b.x_max, b.y_max), c) for c in caps)
        found += bool(s.boxes)
    seen = sum(any(not c.difficult for c in caps) for caps in truth[::2])
    assert seen > 0 and found >= seen - 1
    listed = (out / "ImageSets" / "Main" / "trainval.txt").read_text().split()
    assert len(listed) + len((out / "ImageSets" / "Main" / "test.txt").read_text().split()) == 6
    ev = swarmdock_cli("eval-detector", "--detector", "hue", "--dataset", str(out), "--json",
                       timeout_s=120)  # fmt: skip
    assert ev.returncode == 0, ev.stderr
    row = json.loads(ev.stdout)  # one set: its figures alone
    assert row["domain"] == "cross-domain" and row["mounting"] == "cw90" and row["frames"] == 6


def test_without_prelabels_and_bad_input(
    recording: tuple[Path, list[list[dataset.Box]]], tmp_path: Path
) -> None:
    video, _ = recording
    r = frames(str(video), "--out", str(tmp_path / "a"), "--mounting", "cw90", "--no-prelabel",
               "--limit", "1")  # fmt: skip
    assert r.returncode == 0, r.stderr
    (only,) = dataset.read(tmp_path / "a")
    assert only.boxes == [] and "pre-labelled" not in r.stderr
    not_video = tmp_path / "notes.txt"
    not_video.write_text("not a video")
    bad = frames(str(not_video), "--out", str(tmp_path / "b"), "--mounting", "cw90")
    assert bad.returncode == 2 and "not a video OpenCV can read" in bad.stderr
    assert "Traceback" not in bad.stderr
    missing = frames(str(tmp_path / "gone.avi"), "--out", str(tmp_path / "c"), "--mounting", "up")
    assert missing.returncode == 2 and "invalid choice: 'up'" in missing.stderr
    gone = frames(str(tmp_path / "gone.avi"), "--out", str(tmp_path / "c"), "--mounting", "cw90")
    assert gone.returncode == 2 and "no such file" in gone.stderr
