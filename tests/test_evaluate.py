from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from swarmdock.tools import dataset
from swarmdock.tools.dataset import Box, Sample
from swarmdock.tools.evaluate import FrameResult, coco_map, evaluate, frame_metrics

REQUIRED = {
    "frames",
    "annotated_nonempty",
    "annotated_empty",
    "correct_empty",
    "false_positive_frames",
    "missed_frames",
    "correct_nonempty",
    "success_rate",
    "precision",
    "recall",
    "map50",
    "map50_95",
    "fps",
}


def sample(*boxes: Box) -> Sample:
    return Sample(Path("x.jpg"), 640, 480, list(boxes))


B = Box(100, 100, 120, 116)
TINY = Box(300, 300, 303, 302, difficult=True)


def test_breakdown_on_known_answers() -> None:
    hit = (101.0, 101.0, 119.0, 115.0, 0.9)
    elsewhere = (400.0, 400.0, 420.0, 410.0, 0.8)
    results = [
        FrameResult(sample(), []),  # empty, correct
        FrameResult(sample(), []),  # empty, correct
        FrameResult(sample(), [elsewhere]),  # empty, false positive
        FrameResult(sample(B), [hit]),  # correct
        FrameResult(sample(B), [hit]),  # correct
        FrameResult(sample(B), [hit, elsewhere]),  # correct: the best box decides
        FrameResult(sample(B), []),  # missed
        FrameResult(sample(B), [elsewhere]),  # missed (wrong place)
        FrameResult(sample(TINY), []),  # difficult only: not counted
    ]
    r = frame_metrics(results, decision_threshold=0.5)
    assert (r["frames"], r["annotated_empty"], r["annotated_nonempty"], r["difficult_only"]) == (
        9,
        3,
        5,
        1,
    )
    assert (r["correct_empty"], r["false_positive_frames"]) == (2, 1)
    assert (r["correct_nonempty"], r["missed_frames"], r["wrong_location_frames"]) == (3, 2, 1)
    assert r["success_rate"] == pytest.approx(3 / 5) == r["recall"]
    assert r["precision"] == pytest.approx(3 / 5)  # 5 frames with a detection, 3 right
    assert r["false_positive_rate"] == pytest.approx(1 / 3)


def test_map_perfect_and_empty() -> None:
    perfect = [
        FrameResult(sample(B), [(B.x_min, B.y_min, B.x_max, B.y_max, 0.9)]),
        FrameResult(sample(), []),
        FrameResult(
            sample(B, TINY), [(B.x_min, B.y_min, B.x_max, B.y_max, 0.8), (300, 300, 303, 302, 0.7)]
        ),
    ]
    assert coco_map(perfect) == pytest.approx((1.0, 1.0))
    assert coco_map([FrameResult(sample(B), [])]) == (0.0, 0.0)
    half = [
        FrameResult(sample(B), [(B.x_min, B.y_min, B.x_max, B.y_max, 0.9)]),
        FrameResult(sample(B), []),
    ]
    assert coco_map(half)[0] == pytest.approx(0.5, abs=0.01)


def test_evaluate_reads_a_dataset_and_scores_an_oracle(tmp_path: Path) -> None:
    dataset.write(tmp_path, 15, 5, "yolo", progress=False)
    truth = {str(s.image_path): s.boxes for s in dataset.read(tmp_path)}
    import cv2

    def oracle(img):  # type: ignore[no-untyped-def]
        for path, boxes in truth.items():  # find which image this is
            if cv2.imread(path).shape == img.shape and (cv2.imread(path) == img).all():
                return [(b.x_min, b.y_min, b.x_max, b.y_max, 1.0) for b in boxes]
        raise AssertionError("unknown image")

    r = evaluate(tmp_path, oracle, decision_threshold=0.5, progress=False)
    assert r["success_rate"] == 1.0 and r["false_positive_frames"] == 0 and r["map50"] == 1.0


def test_cli_json_has_every_key(tmp_path: Path) -> None:
    dataset.write(tmp_path, 10, 9, "voc", progress=False)
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "swarmdock.tools",
            "eval-detector",
            "--detector",
            "hue",
            "--dataset",
            str(tmp_path),
            "--json",
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    doc = json.loads(out.stdout)
    assert set(doc) >= REQUIRED
    for k in ("success_rate", "precision", "recall", "map50", "map50_95"):
        assert 0.0 <= doc[k] <= 1.0
    bad = subprocess.run(
        [
            sys.executable,
            "-m",
            "swarmdock.tools",
            "eval-detector",
            "--detector",
            "hue",
            "--dataset",
            str(tmp_path / "nope"),
        ],
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2 and "neither a VOC" in bad.stderr


def test_voc_corners_are_one_based_inside_the_image_and_truncated_at_the_border(
    tmp_path: Path,
) -> None:
    import xml.etree.ElementTree as ET

    from swarmdock.tools.dataset import voc_corners, voc_xml

    w, h = 480, 640
    assert voc_corners(Box(0.0, 0.0, 10.0, 5.0), w, h) == (1, 1, 10, 5)
    assert voc_corners(Box(-3.2, 630.4, 481.0, 650.0), w, h) == (1, 631, w, h)
    doc = ET.fromstring(
        voc_xml("x.jpg", w, h, [Box(-3.2, 630.4, 481.0, 650.0), Box(5.5, 7.0, 9.2, 12.0)], "J")
    )
    objs = doc.findall("object")
    assert [o.findtext("truncated") for o in objs] == ["1", "0"]
    assert [
        int(objs[1].findtext(f"bndbox/{t}") or 0) for t in ("xmin", "ymin", "xmax", "ymax")
    ] == [
        6,
        8,
        10,
        12,
    ]
    # and read back as 0-based edges inside the image
    dataset.write(tmp_path, 6, 5, "voc", progress=False)
    for s in dataset.read(tmp_path):
        for b in s.boxes:
            assert 0 <= b.x_min < b.x_max <= s.width_px and 0 <= b.y_min < b.y_max <= s.height_px
