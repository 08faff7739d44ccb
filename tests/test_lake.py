"""The lake camera (the second renderer), the horizon estimate, the hue detector's horizon ROI,
and the side-by-side evaluation of sets from different sources."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from swarmdock.edge.horizon import estimate_horizon
from swarmdock.schemas import messages as m
from swarmdock.services.hue.detector import HueDetector
from swarmdock.services.hue.params import HueParams
from swarmdock.sim.lake import LakeCamera, random_camera, render_lake
from swarmdock.tools import dataset
from swarmdock.tools.errors import ToolError


def test_lake_frames_have_caps_red_inside_their_boxes() -> None:
    rng = np.random.default_rng(3)
    reds = 0
    for _ in range(12):
        cam = LakeCamera(640, 480, 420.0, 0.6, math.radians(12), 0.0)
        img, boxes = render_lake(rng, camera=cam, n_caps=1)
        assert img.shape == (480, 640, 3) and img.dtype == np.uint8
        for b in boxes:
            assert 0 <= b.x_min < b.x_max <= 640 and 0 <= b.y_min < b.y_max <= 480
            assert 0.3 <= b.distance_m <= 16
            crop = img[
                int(b.y_min) : int(math.ceil(b.y_max)), int(b.x_min) : int(math.ceil(b.x_max))
            ]
            hsv = cv2.cvtColor(crop, cv2.COLOR_BGR2HSV).reshape(-1, 3)
            red = ((hsv[:, 0] <= 12) | (hsv[:, 0] >= 168)) & (hsv[:, 1] >= 60)
            reds += bool(red.any())
    assert reds >= 8  # a cap is red in most frames (dusk, haze and blur dull some)


def test_lake_caps_stand_from_low_to_tall_out_of_the_water() -> None:
    """Other cameras show the cap as a cylinder standing out of the water (boxes about as tall
    as wide): the lake camera draws both flat caps and tall ones, seen from a low, level mast
    where a cap's height shows as itself."""
    rng = np.random.default_rng(5)
    shapes = []
    for _ in range(30):
        cam = LakeCamera(640, 480, 420.0, 0.3, 0.0, 0.0)
        _, boxes = render_lake(rng, camera=cam, n_caps=1, caps=[(1.5, 0.0)])
        shapes += [
            (b.y_max - b.y_min) / (b.x_max - b.x_min)
            for b in boxes
            if b.x_max - b.x_min > 20 and b.x_min > 0 and b.x_max < 640  # near, whole
        ]
    assert len(shapes) >= 20
    tall = sum(r > 0.9 for r in shapes) / len(shapes)
    assert min(shapes) < 0.6 and tall >= 0.2, sorted(shapes)  # flat-only caps: ~5 % tall


def test_a_turned_lake_camera_sees_its_scene_move_the_other_way() -> None:
    """The lake camera's background (sky, shore, water) seen by a level camera turned 0.05 rad
    right is the straight view shifted left by ~f * 0.05 px: a video turns its camera in the
    scene, and everything swings across the image as it would for a real aPad (the lens
    effects, which stay put, are left out: they would hide the shift)."""
    from swarmdock.sim.lake import background, scene_textures

    turn, f = 0.05, 420.0
    views = []
    for yaw in (0.0, turn):
        rng = np.random.default_rng(12)  # the same scene each time
        tex = scene_textures(rng)
        cam = LakeCamera(640, 480, f, 0.6, 0.0, 0.0, yaw_rad=yaw)
        views.append(background(rng, cam, tex)[1])
    straight, turned = views  # at half resolution

    def error(shift_px: int) -> float:
        return float(np.abs(turned[:, 40:280] - straight[:, 40 + shift_px : 280 + shift_px]).mean())

    best = min(range(-16, 17), key=error)
    assert abs(best - f / 2 * math.tan(turn)) <= 1.5, best  # 10.5 px at half resolution


def test_the_horizon_is_found_where_the_camera_puts_it() -> None:
    """On lake frames with a known camera: a found horizon lies at or above the true one (a
    shore's tree line is above the water's edge), rarely below it (a band of light on the water):
    below is what would crop a cap away."""
    rng = np.random.default_rng(4242)
    found = below = 0
    for _ in range(40):
        cam = random_camera(rng)
        img, _ = render_lake(rng, camera=cam)
        hz = estimate_horizon(img)
        if hz is None:
            continue
        found += 1
        below += hz.y_centre_px > cam.horizon_y_px() + 0.03 * cam.height_px
    assert found >= 8
    assert below <= 1


@pytest.mark.parametrize("blur_px", [0.0, 1.5, 3.2])
def test_the_horizons_texture_check_filters_only_the_bands_rows_to_the_same_values(
    blur_px: float,
) -> None:
    """The sky-above-smoother check filters only the rows near the line (and those its blur
    reaches): the same texture values as the whole frame's, and ``np.median``'s medians bit for
    bit, for lines through the middle, tilted, and at the frame's top and bottom edges."""
    from swarmdock.edge.horizon import _median, _texture_bands

    rng = np.random.default_rng(int(blur_px * 10))
    for _ in range(40):
        grey = rng.normal(100, 20, (120, 160)).astype(np.float32)
        intercept, slope = float(rng.uniform(-20, 140)), float(rng.uniform(-0.35, 0.35))
        smooth = cv2.GaussianBlur(grey, (0, 0), blur_px) if blur_px > 0 else grey
        texture = np.abs(cv2.Laplacian(smooth, cv2.CV_32F))
        rows = np.arange(120)[:, None] - (intercept + slope * np.arange(160))[None, :]
        band = max(3.0, 0.12 * 120)
        above, below = _texture_bands(grey, intercept, slope, blur_px)
        assert np.array_equal(above, texture[(rows < -1.5) & (rows > -band)])
        assert np.array_equal(below, texture[(rows > 1.5) & (rows < band)])
        for values in (above, below, above[: max(0, above.size - 1)]):  # odd and even sizes
            if values.size:
                assert _median(values) == np.median(values)
                assert _median(values).dtype == np.median(values).dtype


def test_horizon_of_a_synthetic_tilted_edge_and_none_on_flat_grey() -> None:
    h, w = 480, 640
    yy, xx = np.mgrid[0:h, 0:w]
    line = 150 + 0.1 * (xx - w / 2)  # 5.7 deg of roll
    rng = np.random.default_rng(0)
    grey = np.where(yy < line, 210.0, 70.0)
    waves = cv2.GaussianBlur(rng.normal(0, 60, (h, w)).astype(np.float32), (0, 0), 3)
    grey += np.where(yy < line, rng.normal(0, 2, (h, w)), waves)  # sensor noise; wave texture
    up = np.clip(grey, 0, 255).astype(np.uint8)[..., None].repeat(3, axis=2)
    hz = estimate_horizon(up)
    assert hz is not None
    assert abs(hz.y_centre_px - 150) < 6 and abs(hz.slope - 0.1) < 0.03
    # the same frame mounted sideways gives the same upright line
    raw = cv2.rotate(up, cv2.ROTATE_90_COUNTERCLOCKWISE)  # cw90: raw turned clockwise is upright
    hz2 = estimate_horizon(raw, m.Mounting.CW90)
    assert hz2 is not None and abs(hz2.y_centre_px - hz.y_centre_px) < 3
    assert estimate_horizon(np.full((h, w, 3), 128, np.uint8)) is None


def test_horizon_roi_keeps_a_cap_in_the_upper_quarter() -> None:
    """A less tilted mast than the twin's puts far caps in the upper quarter of the frame, which
    the paper's fixed ROI crops away; the horizon ROI keeps everything from just above the
    horizon down."""
    h, w = 480, 640
    rng = np.random.default_rng(1)
    img = np.empty((h, w, 3), np.uint8)
    img[:60] = (215, 190, 170)  # sky (BGR)
    img[60:] = (90, 60, 30)  # water
    waves = cv2.GaussianBlur(rng.normal(0, 60, (h - 60, w)).astype(np.float32), (0, 0), 3)
    img[60:] = np.clip(img[60:] + waves[..., None], 0, 255).astype(np.uint8)
    cv2.rectangle(img, (300, 90), (316, 100), (20, 20, 220), -1)  # a red cap at row ~95 (< 120)
    # the ROI is what is tested: the rules choose the blob (the learned selection doubts a
    # flat painted rectangle, rightly: no cap looks like one)
    fixed = HueDetector(HueParams(roi_mode="fixed", geometry_checks=False, selection="rules"))
    follow = HueDetector(HueParams(geometry_checks=False, selection="rules"))
    assert fixed.detect(img, m.Mounting.UPRIGHT) is None
    d = follow.detect(img, m.Mounting.UPRIGHT)
    assert d is not None and 295 <= (d.box_raw_px[0] + d.box_raw_px[2]) / 2 <= 320
    assert follow.horizon is not None and abs(follow.horizon.y_centre_px - 60) < 6
    # something red above the horizon (a buoy on the shore, a roof) is outside the ROI
    cv2.rectangle(img, (100, 10), (130, 30), (20, 20, 220), -1)
    d = follow.detect(img, m.Mounting.UPRIGHT)
    assert d is not None and d.box_raw_px[1] > 60


def test_lake_dataset_records_source_mounting_and_distances(tmp_path: Path) -> None:
    out = tmp_path / "lake"
    dataset.write(out, 6, 11, "voc", progress=False, source="lake", mounting=m.Mounting.CW90)
    info = json.loads((out / dataset.INFO_FILE).read_text())
    assert info["source"] == "lake" and info["mounting"] == "cw90"
    samples = dataset.read(out)
    assert len(samples) == 6
    boxes = [b for s in samples for b in s.boxes]
    assert boxes and all(b.distance_m is not None for b in boxes)
    for s in samples:  # raw frames of a cw90 mount: turned clockwise they are upright
        assert (s.width_px, s.height_px) in ((480, 640), (640, 480))


def test_eval_detector_puts_sets_side_by_side_with_their_domain(tmp_path: Path) -> None:
    twin, foreign = tmp_path / "twin", tmp_path / "foreign"
    dataset.write(twin, 8, 21, "voc", progress=False)
    dataset.write(foreign, 8, 22, "voc", progress=False, source="lake")
    (foreign / dataset.INFO_FILE).unlink()  # a set from elsewhere says nothing of itself
    cmd = [sys.executable, "-m", "swarmdock.tools", "eval-detector", "--detector", "hue"]
    cmd += ["--dataset", str(twin), "--dataset", str(foreign), "--mounting", "cw90"]
    cmd += ["--mounting", "upright", "--set", "roi_mode=fixed", "--json"]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True)
    doc = json.loads(out.stdout)
    first, second = doc["datasets"]
    assert (first["domain"], first["source"], first["mounting"]) == ("in-domain", "twin", "cw90")
    assert (second["domain"], second["mounting"]) == ("cross-domain", "upright")
    assert first["bands"]["by"] == "distance_m" and "0-2 m" in first["bands"]
    assert second["bands"]["by"] == "distance_m"  # the lake set records distances too
    bad = subprocess.run([*cmd[:-3], "--set", "roi_mode=sideways"], capture_output=True, text=True)
    assert bad.returncode == 2 and "roi_mode" in bad.stderr
    shutil.rmtree(foreign)


def test_a_lake_video_and_its_truth_replay_frame_by_frame(tmp_path: Path) -> None:
    """`swarmdock dataset --source lake --video`: an approach with empty stretches before and
    after, the truth's visible frames where the renderer drew the cap, read back by replay."""
    from swarmdock.tools.replay import figures, read_truth, replay

    video, truth_csv = dataset.write_lake_video(tmp_path, 40, 9, progress=False)
    truth = read_truth(truth_csv)
    assert len(truth) == 40
    visible = [k for k, t in truth.items() if t.visible]
    assert visible and visible[0] > 0 and visible[-1] < 39  # empty first and last frames
    assert all(-1 <= truth[k].ex <= 1 and -1 <= truth[k].ey <= 1 for k in visible)
    frames, fps, _ = replay(video, mounting=m.Mounting.UPRIGHT, progress=False)
    assert [f["frame"] for f in frames] == list(range(40)) and fps == 10.0
    fig = figures(frames, truth, fps)
    assert fig["visible_frames"] == len(visible) and fig["empty_frames"] == 40 - len(visible)
    # the same scene in every frame: a sideways copy turned back is the same picture
    side, _ = dataset.write_lake_video(
        tmp_path / "cw90", 20, 9, mounting=m.Mounting.CW90, progress=False
    )
    a, b = cv2.VideoCapture(str(video)), cv2.VideoCapture(str(side))
    ok_a, fa = a.read()
    ok_b, fb = b.read()
    assert ok_a and ok_b and fb.shape == (640, 480, 3)
    turned = cv2.rotate(fb, cv2.ROTATE_90_CLOCKWISE).astype(int)
    assert np.abs(turned - fa.astype(int)).mean() < 4  # MJPG of the same frame, turned


def _sky_over_water(sky_rows: int, seed: int = 1) -> np.ndarray:
    h, w = 480, 640
    rng = np.random.default_rng(seed)
    img = np.empty((h, w, 3), np.uint8)
    img[:sky_rows] = (215, 190, 170)  # sky (BGR)
    img[sky_rows:] = (90, 60, 30)  # water with wave texture
    waves = cv2.GaussianBlur(rng.normal(0, 60, (h - sky_rows, w)).astype(np.float32), (0, 0), 3)
    img[sky_rows:] = np.clip(img[sky_rows:] + waves[..., None], 0, 255).astype(np.uint8)
    return img


def test_nn_roi_starts_above_the_horizon_and_takes_all_when_none_is_seen() -> None:
    """The network's ROI follows the horizon (the shipped model's own limits: never more dropped
    than it was trained on), takes the whole frame when the camera looks down at the water (no
    horizon), and is the model's fixed share with roi_mode=fixed; mounted sideways the same."""
    from swarmdock.services.nn.detector import ModelError, OnnxDetector
    from swarmdock.services.nn.params import SHIPPED_MODEL

    follow = OnnxDetector(SHIPPED_MODEL)
    fixed = OnnxDetector(SHIPPED_MODEL, roi_mode="fixed")
    assert 0 < follow.roi_drop_top <= follow.roi_drop_max < 1
    for sky_rows in (40, 60, 120, 250):
        img = _sky_over_water(sky_rows)
        want = min(follow.roi_drop_max, max(0.0, sky_rows / 480 - 0.04))
        assert abs(follow.roi_drop(img, m.Mounting.UPRIGHT) - want) < 0.015
        raw = cv2.rotate(img, cv2.ROTATE_90_COUNTERCLOCKWISE)  # a cw90 mount of the same view
        assert abs(follow.roi_drop(raw, m.Mounting.CW90) - want) < 0.015
        assert fixed.roi_drop(img, m.Mounting.UPRIGHT) == fixed.roi_drop_top
    water_only = _sky_over_water(0)
    assert follow.roi_drop(water_only, m.Mounting.UPRIGHT) == 0.0  # a cap in its top rows stays
    try:
        OnnxDetector(SHIPPED_MODEL, roi_mode="sideways")
    except ModelError as exc:
        assert "roi_mode" in str(exc)
    else:
        raise AssertionError("an unknown roi_mode was accepted")


def test_eval_detector_takes_nn_roi_settings_and_names_a_wrong_one(tmp_path: Path) -> None:
    lake = tmp_path / "lake"
    dataset.write(lake, 6, 23, "voc", progress=False, source="lake")
    cmd = [sys.executable, "-m", "swarmdock.tools", "eval-detector", "--detector", "nn"]
    cmd += ["--dataset", str(lake), "--json"]
    runs = {}
    for mode in ("horizon", "fixed"):
        out = subprocess.run([*cmd, "--set", f"roi_mode={mode}"], capture_output=True, text=True)
        assert out.returncode == 0, out.stderr
        runs[mode] = json.loads(out.stdout)
    assert runs["horizon"]["frames"] == runs["fixed"]["frames"] == 6
    # the verifier is on by default and its threshold decides; off, the detector's own
    out = subprocess.run([*cmd, "--set", "verify=false"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    alone = json.loads(out.stdout)
    from swarmdock.services.nn.detector import BoxVerifier, OnnxDetector
    from swarmdock.services.nn.params import SHIPPED_MODEL, SHIPPED_VERIFIER

    assert runs["horizon"]["decision_threshold"] == BoxVerifier(SHIPPED_VERIFIER).score_threshold
    assert alone["decision_threshold"] == OnnxDetector(SHIPPED_MODEL).score_threshold
    for bad, word in (
        ("roi_mode=sideways", "roi_mode"),
        ("hue_low=3", "hue_low"),
        ("verify=maybe", "verify"),
    ):
        out = subprocess.run([*cmd, "--set", bad], capture_output=True, text=True)
        assert out.returncode == 2 and word in out.stderr, out.stderr
    # a model that does not say it was trained on varying crops runs the fixed ROI, and says so
    import onnx

    model = onnx.load(str(SHIPPED_MODEL))
    keep = [p for p in model.metadata_props if p.key != "roi_drop_max"]
    del model.metadata_props[:]
    model.metadata_props.extend(keep)
    plain = tmp_path / "plain.onnx"
    onnx.save(model, str(plain))
    out = subprocess.run(
        [*cmd, "--model", str(plain), "--set", "roi_mode=horizon"], capture_output=True, text=True
    )
    assert out.returncode == 0 and "roi_drop_max" in out.stderr, out.stderr
    assert json.loads(out.stdout)["frames"] == 6


def test_a_round_float_is_drawn_round_and_a_drum_square() -> None:
    """The lake camera can draw its ball buoys as spheres (``ball_share``): an arc above the
    waterline, unlike the squat drum, the cap's own shape (a harbour video's round orange float
    made a track: the shipped detector had never seen one, the verifier pair's second member
    had)."""
    from swarmdock.sim.lake import _cylinder, _sphere

    cam = LakeCamera(640, 480, 500.0, 1.0, 0.05, 0.0)
    colour = np.array([0.1, 0.2, 0.9], np.float32)

    def silhouette(draw: str) -> tuple[float, float]:
        img = np.full((480, 640, 3), 0.5, np.float32)
        if draw == "ball":
            _sphere(img, cam, 0.0, 4.0, -1.0 + 0.6 * 0.3, 0.3, colour, 1, 1.0)
        else:
            _cylinder(img, cam, 0.0, 4.0, -1.0, -1.0 + 1.6 * 0.3, 0.3, colour, colour, 1, 1.0)
        red = (img[..., 2] - img[..., 1]) > 0.2
        ys, xs = np.nonzero(red)
        assert len(xs) > 500, draw  # in view, and large
        box = (xs.max() - xs.min() + 1) * (ys.max() - ys.min() + 1)
        # how much of its box it fills, and whether its top rows are narrower than its widest
        top = red[ys.min() : ys.min() + 3].sum(axis=1).max()
        return len(xs) / box, top / (xs.max() - xs.min() + 1)

    ball_fill, ball_top = silhouette("ball")
    drum_fill, drum_top = silhouette("drum")
    assert ball_fill < 0.88 < drum_fill, (ball_fill, drum_fill)
    assert ball_top < 0.5 < drum_top, (ball_top, drum_top)


def test_round_balls_change_only_the_balls() -> None:
    """The share of round balls moves no random draw: the same caps in the same boxes, and the
    frames differ only where a ball is drawn (a few of them); 0 is the shipped training frames."""
    differ = 0
    for seed in range(12):
        drums, drum_boxes = render_lake(np.random.default_rng(seed))
        balls, ball_boxes = render_lake(np.random.default_rng(seed), ball_share=0.25)
        assert ball_boxes == drum_boxes
        differ += not np.array_equal(drums, balls)
    assert 0 < differ < 12
    frames = dataset.generate_lake(1, 3, progress=False, source="harbour", ball_share=0.25)
    with pytest.raises(ToolError, match="lake camera's"):
        next(iter(frames))


def test_slabs_are_wide_flat_unlabelled_look_alikes(tmp_path: Path) -> None:
    """The lake camera's floating boards and pucks (``slabs``): never labelled as caps, wide
    and flat where drawn; 0 draws nothing (the frames of every set made before them); the
    dataset tool takes them for lake stills only and records them."""
    for seed in range(8):
        plain = render_lake(np.random.default_rng(seed))
        assert np.array_equal(plain[0], render_lake(np.random.default_rng(seed), slabs=0)[0])
        _img, boxes = render_lake(np.random.default_rng(seed), n_caps=0, slabs=4)
        assert boxes == []
    from swarmdock.sim.lake import _cylinder

    cam = LakeCamera(640, 480, 500.0, 1.0, 0.05, 0.0)
    img = np.full((480, 640, 3), 0.5, np.float32)
    colour = np.array([0.1, 0.2, 0.8], np.float32)
    _cylinder(img, cam, 0.0, 4.0, -1.0, -1.0 + 0.03, 0.25, colour * 0.7, colour, 1, 1.0)
    ys, xs = np.nonzero((img[..., 2] - img[..., 1]) > 0.2)
    assert len(xs) > 100 and (xs.max() - xs.min() + 1) > 3 * (ys.max() - ys.min() + 1)
    root = tmp_path / "slabs"
    assert (
        dataset.entry(
            ["--source", "lake", "--out", str(root), "--count", "2", "--slabs", "3", "--quiet"]
        )
        == 0
    )
    assert json.loads((root / "swarmdock-dataset.json").read_text())["slabs"] == 3
    with pytest.raises(SystemExit):
        dataset.entry(
            ["--source", "harbour", "--out", str(tmp_path / "h"), "--count", "2", "--slabs", "3"]
        )
