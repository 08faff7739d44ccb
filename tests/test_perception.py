"""Renderer, datasets and the hue detector on rendered frames with known boxes."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import cv2
import numpy as np
import pytest

from swarmdock.schemas import imaging
from swarmdock.schemas import messages as m
from swarmdock.services.hue.clahe import clahe_at
from swarmdock.services.hue.detector import HueDetector
from swarmdock.services.hue.params import HueParams
from swarmdock.sim.render import Appearance, Renderer
from swarmdock.tools import dataset


def scene(
    mussels: list[tuple[float, float]],
    *,
    debris: list[tuple[float, float]] = (),  # type: ignore[assignment]
    yaw: float = 0.0,
) -> m.SimWorldState:
    return m.SimWorldState(
        sender_id="t",
        capture_ns=0,
        publish_ns=0,
        apad_id="apad1",
        apad=m.BodyPose(north_m=0.0, east_m=0.0, yaw_rad=yaw),
        pan_angle_rad=0.0,
        pan_moving=False,
        pan_dock_index=0,
        amussels=[
            m.SimAMussel(
                amussel_id=f"m{i}",
                mode=m.AMusselMode.SURFACE,
                battery_soc=0.5,
                pose=m.BodyPose(north_m=n, east_m=e),
            )
            for i, (n, e) in enumerate(mussels)
        ],
        distractors=[
            m.SimDistractor(kind="debris", north_m=n, east_m=e, radius_m=0.03, hue_deg=0.0)
            for n, e in debris
        ],
        wave_height_m=0.02,
        wave_period_s=2.0,
        sun_elevation_rad=0.7,
        seed=1,
        sim_time_ns=0,
    )


def test_mounting_transforms_roundtrip() -> None:
    for mount in m.Mounting:
        for u, v in ((0.0, 0.0), (100.5, 33.0), (640.0, 480.0)):
            x, y = imaging.raw_to_upright_px(u, v, 640, 480, mount)
            assert imaging.upright_px_to_raw(x, y, 640, 480, mount) == pytest.approx((u, v))
    # sideways camera: the raw frame's left edge is the world's top
    assert imaging.raw_to_norm(0.0, 240.0, 640, 480, m.Mounting.CW90) == pytest.approx((0.0, 1.0))
    assert imaging.roi_raw_px(640, 480, m.Mounting.CW90, 0.25) == (160, 0, 640, 480)
    # normalised offsets (y up) back to the upright pixels they came from, as drawn
    for x, y in ((0.0, 0.0), (120.0, 400.5), (480.0, 640.0)):
        ex, ey = imaging.upright_px_to_norm(x, y, 480, 640)
        assert imaging.norm_to_upright_px(ex, ey, 480, 640) == pytest.approx((x, y))


@pytest.mark.parametrize(("north", "east"), [(1.5, 0.2), (3.0, -0.5), (6.0, 1.0)])
def test_rendered_box_matches_projected_geometry(north: float, east: float) -> None:
    r = Renderer(seed=3)
    out = r.render(scene([(north, east)]))
    assert len(out.truths) == 1
    gt = out.truths[0]
    cam = r.camera
    p = cam.project(north, east, cam.mast_height_m - 0.10, pitch_rad=cam.tilt_rad, roll_rad=0.0)
    assert p is not None
    x_up, y_up, depth = p
    ex, ey = imaging.upright_px_to_norm(x_up, y_up, *cam.up_size)
    x0, y0, x1, y1 = gt.box_norm
    assert x0 <= ex <= x1 and y0 - 0.02 <= ey <= y1 + 0.02  # the cap's top centre is on the box
    width_px = (x1 - x0) * cam.up_size[0] / 2
    assert width_px == pytest.approx(cam.focal_px * 0.12 / depth, rel=0.15)
    # and the box really holds the red pixels of the cap
    hsv = cv2.cvtColor(out.raw, cv2.COLOR_BGR2HSV)
    red = ((hsv[..., 0] < 8) | (hsv[..., 0] > 168)) & (hsv[..., 1] > 120) & (hsv[..., 2] > 70)
    bx0, by0, bx1, by1 = (int(round(v)) for v in gt.box_raw_px)
    inside = red[by0 : by1 + 1, bx0 : bx1 + 1].sum()
    assert inside >= 0.5 * red[:, 160:].sum()


def test_renderer_is_reproducible_and_bounded() -> None:
    w = scene([(2.0, 0.0)])
    a = Renderer(seed=5).render(w).raw
    b = Renderer(seed=5).render(w).raw
    assert a.shape == (480, 640, 3) and a.dtype == np.uint8
    assert np.array_equal(a, b)
    ir = Renderer(seed=5).render(w, channel="ir").raw
    assert ir.ndim == 2 and ir.max() > 200


@pytest.mark.parametrize("selection", ["learned", "rules"])
@pytest.mark.parametrize("seed", range(6))
def test_hue_detector_finds_the_cap_under_random_appearance(seed: int, selection: str) -> None:
    rng = np.random.default_rng(seed)
    r = Renderer(seed=seed, appearance=Appearance.random(rng))
    north, east = float(rng.uniform(1.0, 5.0)), float(rng.uniform(-0.3, 0.3))
    out = r.render(scene([(north, east * north)]))
    (gt,) = out.truths
    found = HueDetector(HueParams(selection=selection)).detect(out.raw, m.Mounting.CW90)
    assert found is not None
    x0, y0, x1, y1 = gt.box_norm
    assert x0 - 0.01 <= found.ex_norm <= x1 + 0.01 and y0 - 0.01 <= found.ey_norm <= y1 + 0.01


@pytest.mark.parametrize(("clip", "grid"), [(2.0, 8), (0.5, 3), (40.0, 16), (2.0, 1)])
def test_clahe_at_the_kept_pixels_is_opencvs_clahe_there(clip: float, grid: int) -> None:
    """The detector's sparse CLAHE, held to ``cv2.createCLAHE`` at every pixel: rendered value
    planes cropped to sizes that are and are not multiples of the grid (OpenCV pads those),
    random noise, and a flat plane (clipping redistributes nearly everything)."""
    rng = np.random.default_rng(grid)
    planes = []
    for seed in range(3):
        raw = (
            Renderer(seed=seed, appearance=Appearance.random(rng))
            .render(scene([(2.0 + seed, 0.1)]))
            .raw
        )
        v = cv2.cvtColor(raw, cv2.COLOR_BGR2HSV)[:, :, 2]
        planes += [v, v[137:, :], v[:, 211:], v[5:301, 3:483]]
    planes += [rng.integers(0, 256, (97, 131), dtype=np.uint8), np.full((64, 48), 90, np.uint8)]
    reference = cv2.createCLAHE(clipLimit=clip, tileGridSize=(grid, grid))
    for v in planes:
        v = np.ascontiguousarray(v)
        ys, xs = np.nonzero(np.ones_like(v))
        got = clahe_at(v, ys, xs, clip_limit=clip, grid=grid)
        assert np.array_equal(got, reference.apply(v)[ys, xs]), v.shape
    some = rng.choice(v.size, 50, replace=False)  # a few scattered pixels: only their tiles
    ys, xs = np.unravel_index(some, v.shape)
    assert np.array_equal(
        clahe_at(v, ys, xs, clip_limit=clip, grid=grid), reference.apply(v)[ys, xs]
    )


def test_the_hue_mask_is_the_papers_dense_clahe_mask() -> None:
    """Sparse (few red pixels) or dense (many), the mask is the paper's: CLAHE over the whole
    ROI, thresholded, and-ed with the hue and saturation masks."""
    det = HueDetector()
    p = det.params
    frames = [Renderer(seed=s).render(scene([(1.5 + s, 0.05 * s)])).raw for s in range(4)]
    red = frames[0].copy()
    red[200:, :] = (20, 20, 200)  # a red-tinted half: too many kept pixels for the sparse path
    for raw in [*frames, red]:
        got, roi = det.mask(raw, m.Mounting.CW90)
        crop = raw[roi[1] : roi[3], roi[0] : roi[2]]
        h, s, v = cv2.split(cv2.cvtColor(crop, cv2.COLOR_BGR2HSV))
        red = (h <= p.hue_low_max) | ((h >= p.hue_high_min) & (h <= 180))
        want = red & (s >= p.sat_min) & (det._clahe.apply(v) >= p.val_min)
        assert np.array_equal(got > 0, want)
    assert cv2.countNonZero(got) * 16 > got.size  # the red half took the dense path


@pytest.mark.parametrize(
    ("low_max", "high_min", "sat_min"),
    [(8, 168, 120), (8, 168, 0), (0, 180, 1), (180, 0, 50), (30, 10, 255), (179, 180, 0)],
)
def test_the_hue_mask_keeps_exactly_the_red_band_for_any_bounds(
    low_max: int, high_min: int, sat_min: int
) -> None:
    """Red is hue <= hue_low_max or hue >= hue_high_min (up to 180), saturated: whatever the
    bounds, crossing ones (everything red) and a zero saturation floor included."""
    p = HueParams(
        roi_mode="fixed",
        roi_drop_top=0.0,
        hue_low_max=low_max,
        hue_high_min=high_min,
        sat_min=sat_min,
        val_min=0,
    )
    det = HueDetector(p)
    raw = np.random.default_rng(low_max + high_min).integers(0, 256, (64, 80, 3), np.uint8)
    got, roi = det.mask(raw, m.Mounting.UPRIGHT)
    h, s, _ = cv2.split(cv2.cvtColor(raw[roi[1] : roi[3], roi[0] : roi[2]], cv2.COLOR_BGR2HSV))
    want = ((h <= low_max) | ((h >= high_min) & (h <= 180))) & (s >= sat_min)
    assert want.any() and np.array_equal(got > 0, want)


def test_hue_detector_on_empty_water_and_on_flat_debris() -> None:
    det = HueDetector()
    assert det.detect(Renderer(seed=2).render(scene([])).raw, m.Mounting.CW90) is None
    near_debris = Renderer(seed=2).render(scene([], debris=[(1.2, 0.1)])).raw
    assert det.detect(near_debris, m.Mounting.CW90) is None  # flat, too small for a cap there
    # the rules' perspective checks are what reject it there: without them the rules take it
    rules = HueParams(selection="rules")
    assert HueDetector(rules).detect(near_debris, m.Mounting.CW90) is None
    unchecked = rules.model_copy(update={"geometry_checks": False})
    assert HueDetector(unchecked).detect(near_debris, m.Mounting.CW90) is not None


def test_hue_detector_ignores_the_sky_strip_and_prefers_the_cap_over_its_reflection() -> None:
    img = np.full((480, 640, 3), (120, 100, 60), np.uint8)
    cv2.circle(img, (60, 240), 20, (0, 0, 255), -1)  # raw left = upright top: in the dropped 25 %
    assert HueDetector(HueParams(geometry_checks=False)).detect(img, m.Mounting.CW90) is None
    out = Renderer(seed=1, appearance=Appearance(reflection_strength=0.9)).render(
        scene([(1.6, 0.0)])
    )
    found = HueDetector().detect(out.raw, m.Mounting.CW90)
    assert found is not None
    y0, y1 = out.truths[0].box_norm[1], out.truths[0].box_norm[3]
    assert y0 - 0.01 <= found.ey_norm <= y1 + 0.01


def test_ir_mode_finds_the_bright_tape() -> None:
    out = Renderer(seed=4).render(scene([(2.5, 0.3)]), channel="ir")
    found = HueDetector().detect_ir(out.raw, m.Mounting.CW90)
    assert found is not None
    x0, _, x1, _ = out.truths[0].box_norm
    assert x0 <= found.ex_norm <= x1


@pytest.mark.parametrize("fmt", ["voc", "yolo"])
def test_dataset_roundtrip(tmp_path: Path, fmt: str) -> None:
    n = dataset.write(tmp_path, 12, 42, fmt, progress=False)
    assert n == 12
    samples = dataset.read(tmp_path)
    assert len(samples) == 12
    again = list(dataset.generate(12, 42, progress=False))
    for s, (_raw, boxes, _q) in zip(samples, again, strict=True):
        assert (s.width_px, s.height_px) == (640, 480)
        assert len(s.boxes) == len(boxes)
        for a, b in zip(s.boxes, boxes, strict=True):
            tol = 1.0 if fmt == "voc" else 0.01
            assert (a.x_min, a.y_min, a.x_max, a.y_max) == pytest.approx(
                (b.x_min, b.y_min, b.x_max, b.y_max), abs=tol
            )
            assert a.difficult == b.difficult
    if fmt == "yolo":  # as Ultralytics reads it: splits, data.yaml, five columns
        assert "train: images/train" in (tmp_path / "data.yaml").read_text()
        labels = list((tmp_path / "labels").rglob("*.txt"))
        assert {p.parent.name for p in labels} == {"train", "val"}
        assert all(len(line.split()) == 5 for p in labels for line in p.read_text().splitlines())
    if fmt == "voc":  # the files LabelImg reads and writes
        sets = tmp_path / "ImageSets" / "Main"
        counts = {n: (sets / f"{n}.txt").read_text().count("\n") for n in ("train", "val", "test")}
        assert counts == {"train": 10, "val": 1, "test": 1}
        assert (sets / "trainval.txt").read_text().count("\n") == 11
        root = ET.parse(next((tmp_path / "Annotations").glob("*.xml"))).getroot()
        assert root.tag == "annotation" and root.find("size/width").text == "640"  # type: ignore[union-attr]
        assert (tmp_path / "JPEGImages" / root.findtext("filename")).exists()  # type: ignore[operator]


def test_dataset_reader_names_the_bad_file(tmp_path: Path) -> None:
    (tmp_path / "labels").mkdir()
    (tmp_path / "images").mkdir()
    cv2.imwrite(str(tmp_path / "images" / "a.jpg"), np.zeros((10, 10, 3), np.uint8))
    (tmp_path / "labels" / "a.txt").write_text("0 0.5 zero 0.1 0.1\n")
    with pytest.raises(dataset.DatasetError, match=r"a\.txt:1"):
        dataset.read(tmp_path)
    with pytest.raises(dataset.DatasetError, match="neither"):
        dataset.read(tmp_path / "images")
