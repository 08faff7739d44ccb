"""Labelled image sets from the camera twin, in Pascal VOC (as LabelImg writes it) or YOLO text
format, with every appearance parameter randomised; and a reader for both formats.

Images are the raw (sideways) camera frames, as the detectors receive them; boxes are raw-frame
pixels. Caps narrower than ``difficult_below_px`` are marked ``difficult`` (VOC's flag for
objects too small to be fairly required), which the mAP evaluation ignores, as VOC does.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import sys
import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from rich.progress import Progress

from swarmdock.edge.mounting import to_raw
from swarmdock.runtime.frames import encode_jpeg
from swarmdock.schemas import imaging
from swarmdock.schemas import messages as m
from swarmdock.sim.harbour import HarbourCamera, render_harbour
from swarmdock.sim.lake import LakeCamera, render_lake
from swarmdock.sim.render import Appearance, CameraModel, Renderer
from swarmdock.tools.argcheck import make_dir
from swarmdock.tools.errors import ToolError

CLASS_NAME = "amussel"
#: written beside a generated set: which renderer made it and how its frames are mounted
INFO_FILE = "swarmdock-dataset.json"


@dataclass(frozen=True)
class Box:
    x_min: float
    y_min: float
    x_max: float
    y_max: float
    difficult: bool = False
    name: str = CLASS_NAME
    #: distance from the lens where the set knows it (our generators write it; VOC tools
    #: ignore the extra element)
    distance_m: float | None = None


@dataclass
class Sample:
    image_path: Path
    width_px: int
    height_px: int
    boxes: list[Box] = field(default_factory=list)


def random_scene(rng: np.random.Generator, *, index: int) -> m.SimWorldState:
    """A world state with 0-3 aMussels mostly in the camera's field of view."""
    yaw = float(rng.uniform(-math.pi, math.pi))
    dock = int(rng.integers(0, 4))
    pan_err = float(rng.uniform(-0.06, 0.06))
    cam_yaw = yaw + dock * math.pi / 2 + pan_err
    n = int(rng.choice([0, 1, 1, 1, 2, 3], p=[0.22, 0.3, 0.2, 0.13, 0.1, 0.05]))
    wave_h = float(rng.choice([0.01, 0.03, 0.08, 0.16, 0.25]))
    mussels = []
    for i in range(n):
        d = float(np.exp(rng.uniform(math.log(0.7), math.log(14.0))))
        b = cam_yaw + float(rng.uniform(-0.45, 0.45))
        heave = float(rng.uniform(-0.5, 0.5)) * wave_h
        mussels.append(
            m.SimAMussel(
                amussel_id=f"m{i}",
                mode=m.AMusselMode.SURFACE,
                battery_soc=0.5,
                pose=m.BodyPose(north_m=d * math.cos(b), east_m=d * math.sin(b), down_m=-heave),
            )
        )
    distractors = []
    # lily pads are common; a piece of red debris is in view in about a third of the frames
    kinds = ["lily_pad"] * int(rng.integers(0, 4)) + (["debris"] if rng.random() < 0.35 else [])
    for kind in kinds:
        d = float(rng.uniform(1.0, 10.0))
        b = cam_yaw + float(rng.uniform(-0.5, 0.5))
        distractors.append(
            m.SimDistractor(
                kind=kind,  # type: ignore[arg-type]
                north_m=d * math.cos(b),
                east_m=d * math.sin(b),
                radius_m=float(
                    rng.uniform(0.015, 0.04) if kind == "debris" else rng.uniform(0.08, 0.25)
                ),
                hue_deg=float(
                    rng.choice([0.0, 10.0, 25.0, 350.0]) if kind == "debris" else rng.uniform(0, 60)
                ),
            )
        )
    roll, pitch = (float(x) for x in rng.normal(0, min(0.05, 0.25 * wave_h), 2))
    return m.SimWorldState(
        sender_id="dataset",
        capture_ns=index,
        publish_ns=index,
        apad_id="apad1",
        apad=m.BodyPose(north_m=0.0, east_m=0.0, yaw_rad=yaw, roll_rad=roll, pitch_rad=pitch),
        pan_angle_rad=dock * math.pi / 2 + pan_err,
        pan_moving=False,
        pan_dock_index=dock,
        amussels=mussels,
        distractors=distractors,
        wave_height_m=wave_h,
        wave_period_s=2.0,
        sun_elevation_rad=0.7,
        seed=index,
        sim_time_ns=int(rng.uniform(0, 1e12)),
    )


SOURCES = ("twin", "lake", "harbour")
#: sources no detector trains on: their sets are cross-domain for every shipped detector (the
#: harbour camera; a recording's frames, ``swarmdock frames``)
EVALUATION_ONLY = ("harbour", "recording")
#: the upright renderers (every source but the twin): their frame function and camera
_UPRIGHT: dict[str, tuple[Callable[..., tuple[Any, list[Any]]], Callable[..., Any]]] = {
    "lake": (render_lake, LakeCamera),
    "harbour": (render_harbour, HarbourCamera),
}


def _difficult(width_px: float, height_px: float, below_px: float) -> bool:
    return width_px < below_px or height_px < below_px * 0.5


def generate_lake(  # type: ignore[no-untyped-def]
    count: int,
    seed: int,
    *,
    mounting: m.Mounting = m.Mounting.UPRIGHT,
    difficult_below_px: float = 6.0,
    progress: bool = True,
    source: str = "lake",
    ball_share: float = 0.0,
    slabs: int = 0,
):
    """Yield (frame, boxes, jpeg quality) from an upright renderer (``source``: the lake
    camera, ``swarmdock.sim.lake``, or the harbour camera, ``swarmdock.sim.harbour``), the
    frame turned to ``mounting`` (its raw orientation); ``ball_share``: the lake camera's
    buoys drawn round, ``slabs``: its floating boards and pucks (``render_lake``)."""
    render = _UPRIGHT[source][0]
    if ball_share or slabs:
        if source != "lake":
            raise ToolError(
                f"ball_share and slabs are the lake camera's, not the {source} camera's"
            )
        render = functools.partial(render, ball_share=ball_share, slabs=slabs)
    rng = np.random.default_rng(seed)
    with Progress(disable=not progress, transient=True) as bar:
        task = bar.add_task(f"rendering {source} frames", total=count)
        for _ in range(count):
            up, lake_boxes = render(rng)
            raw = to_raw(up, mounting)
            rh, rw = raw.shape[:2]
            boxes = []
            for b in lake_boxes:
                bw, bh = b.x_max - b.x_min, b.y_max - b.y_min
                boxes.append(
                    Box(
                        *imaging.upright_box_to_raw_px(
                            (b.x_min, b.y_min, b.x_max, b.y_max), rw, rh, mounting
                        ),
                        difficult=_difficult(bw, bh, difficult_below_px),
                        distance_m=round(b.distance_m, 3),
                    )
                )
            yield raw, boxes, int(rng.integers(35, 96))
            bar.advance(task)


def write_lake_video(
    out: Path,
    frames: int,
    seed: int,
    *,
    mounting: m.Mounting = m.Mounting.UPRIGHT,
    fps: float = 10.0,
    progress: bool = True,
    source: str = "lake",
) -> tuple[Path, Path]:
    """An approach recorded by ``source``'s camera (the lake or the harbour camera):
    ``out/approach.avi`` (MJPG, ``mounting``),
    ``out/truth.csv`` (``frame_index, visible, ex, ey, distance_m``; ex / ey world-upright),
    ``out/imu.csv`` (the IMU's log, 50 Hz: ``time_s, roll_rad, pitch_rad, yaw_rate_radps``) and
    ``out/vehicle.toml`` (the camera's calibration as a vehicle file's fusion section).

    One scene per seed: the camera on a random mast, pitching and rolling with the waves; the
    aPad turns towards an aMussel that is out of view at first, closes from 8-14 m to 1-1.6 m,
    and turns away in the last 15 % of the frames, so the video has empty stretches before and
    after the approach. The harbour camera moves through its scene (buoys and fenders pass by
    and swing across the image as it turns); the lake camera turns in place in its scene (its
    buoys, debris and shore swing across the image with the turns) while the aMussel comes
    closer."""
    if frames < 20:
        raise ToolError("a video needs at least 20 frames")
    render, camera = _UPRIGHT[source]
    pick = np.random.default_rng(seed)
    w, h = (640, 480)
    hfov = math.radians(float(pick.uniform(55, 85)))
    focal = w / 2 / math.tan(hfov / 2)
    mast = float(pick.uniform(0.3, 1.0))
    start_m, end_m = float(pick.uniform(8, 14)), float(pick.uniform(1.0, 1.6))
    # tilted so the aMussel at the end of the approach is still in view, 60 % down the lower half
    half_vfov = math.atan(h / 2 / focal)
    tilt = math.atan(mast / end_m) - 0.6 * half_vfov
    pitch_amp = math.radians(float(pick.uniform(0.5, 3.0)))
    wave_period_s = float(pick.uniform(1.5, 4.0))
    out_bearing = (hfov / 2 + 0.4) * float(pick.choice([-1.0, 1.0]))
    aim = float(pick.uniform(-0.15, 0.15))
    turn_in, turn_out = int(frames * pick.uniform(0.1, 0.2)), int(frames * 0.85)
    sweep = max(1, min(8, frames - 2 - turn_out))  # out of view by the end

    def bearing_at(k: float) -> float:
        """The aMussel's bearing right of the camera's heading at frame ``k`` (fractional); the
        turns ease in and out (a hull's yaw rate has no steps, and the IMU log samples it)."""

        def ease(u: float) -> float:
            u = min(1.0, max(0.0, u))
            return u * u * (3.0 - 2.0 * u)

        if k < turn_out:  # turning towards it over 10 frames, then holding it
            return out_bearing + (aim - out_bearing) * ease((k - turn_in) / 10)
        return aim + (out_bearing - aim) * ease((k - turn_out) / sweep)  # and away

    out.mkdir(parents=True, exist_ok=True)
    video, truth = out / "approach.avi", out / "truth.csv"
    size = (w, h) if mounting == m.Mounting.UPRIGHT else (h, w)
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter.fourcc(*"MJPG"), fps, size)
    rows = ["frame_index,visible,ex,ey,distance_m"]
    try:
        with Progress(disable=not progress, transient=True) as bar:
            task = bar.add_task(f"rendering the {source} video", total=frames)
            for k in range(frames):
                t = k / fps
                phase = 2 * math.pi * t / wave_period_s
                d = start_m + (end_m - start_m) * k / (turn_out - 1) if k < turn_out else end_m
                bearing = bearing_at(k)
                attitude = (
                    tilt + pitch_amp * math.sin(phase),
                    0.6 * pitch_amp * math.sin(phase + 1.0),
                )
                if source == "harbour":
                    # the camera moves through a fixed scene: along the line from where it
                    # started to the aMussel, turned so the aMussel is at ``bearing``
                    cap_x, cap_y = start_m * math.sin(out_bearing), start_m * math.cos(out_bearing)
                    pose = {
                        "x_m": cap_x - d * math.sin(out_bearing),
                        "y_m": cap_y - d * math.cos(out_bearing),
                        "yaw_rad": out_bearing - bearing,
                    }
                    cam = camera(w, h, focal, mast, *attitude, **pose)
                    cap_at = (d, bearing)  # from the camera's heading
                else:  # the lake camera turns in place in its scene; the aMussel comes closer
                    cam = camera(w, h, focal, mast, *attitude, yaw_rad=out_bearing - bearing)
                    cap_at = (d, out_bearing)  # from the scene's +y
                img, caps = render(
                    np.random.default_rng(seed),
                    camera=cam,
                    n_caps=0,
                    caps=[cap_at],
                    frame_rng=np.random.default_rng([seed, k]),
                    wave_offset_m=(0.05 * t, 0.3 * t),
                )
                cap = next(iter(caps), None)
                visible = cap is not None and cap.x_max - cap.x_min >= 3
                if visible and cap is not None:
                    ex = (cap.x_min + cap.x_max) / w - 1.0
                    ey = 1.0 - (cap.y_min + cap.y_max) / h
                    rows.append(f"{k},1,{ex:.5f},{ey:.5f},{d:.3f}")
                else:
                    rows.append(f"{k},0,,,{d:.3f}")
                writer.write(to_raw(img, mounting))
                bar.advance(task)
    finally:
        writer.release()
    truth.write_text("\n".join(rows) + "\n")
    # what the aPad's IMU logged beside the video (50 Hz): the camera's wave pitch and roll,
    # and its turn (the heading turns right as the aMussel's bearing goes left)
    # The roll as the twin's IMU gives it: positive turns the image's content clockwise (the
    # twin's and the harbour camera's roll); the lake camera's own roll turns it the other way
    # (until stop 55 its videos logged the lake camera's value, so a fusion that undid the
    # roll doubled it there)
    roll_sign = -1.0 if source == "lake" else 1.0
    imu = ["time_s,roll_rad,pitch_rad,yaw_rate_radps"]
    for j in range(int(frames / fps * 50) + 1):
        t, dt = j / 50, 1e-3
        phase = 2 * math.pi * t / wave_period_s
        r = -(bearing_at((t + dt) * fps) - bearing_at((t - dt) * fps)) / (2 * dt)
        imu.append(
            f"{t:.3f},{roll_sign * 0.6 * pitch_amp * math.sin(phase + 1.0):.6f},"
            f"{pitch_amp * math.sin(phase):.6f},{r:.6f}"
        )
    (out / "imu.csv").write_text("\n".join(imu) + "\n")
    # and the calibration of the camera that recorded it, for `swarmdock replay --config`
    (out / "vehicle.toml").write_text(
        f"# the {source} camera that recorded approach.avi (swarmdock replay --config)\n"
        f"[services.fusion]\nfocal_px = {focal:.3f}\nup_width_px = {w}\n"
        f"up_height_px = {h}\ncamera_tilt_rad = {tilt:.5f}\n"
    )
    return video, truth


def generate(count: int, seed: int, *, difficult_below_px: float = 6.0, progress: bool = True):  # type: ignore[no-untyped-def]
    """Yield (raw BGR frame, boxes, jpeg quality) for ``count`` randomised camera-twin scenes."""
    rng = np.random.default_rng(seed)
    renderer = Renderer(CameraModel(), seed=seed)
    with Progress(disable=not progress, transient=True) as bar:
        task = bar.add_task("rendering", total=count)
        for i in range(count):
            if i % 8 == 0:  # a new look every few frames
                renderer.set_appearance(Appearance.random(rng))
            world = random_scene(rng, index=i)
            out = renderer.render(world)
            boxes = [
                Box(
                    *gt.box_raw_px,
                    difficult=_difficult(gt.width_px, gt.height_px, difficult_below_px)
                    or gt.visible_fraction < 0.3,
                    distance_m=round(gt.distance_m, 3),
                )
                for gt in out.truths
            ]
            yield out.raw, boxes, renderer.appearance.jpeg_quality
            bar.advance(task)


def voc_corners(b: Box, w: int, h: int) -> tuple[int, int, int, int]:
    """VOC / LabelImg pixel corners: 1-based, inclusive, inside the image. A box's edges are
    continuous 0-based coordinates; pixel k (0-based) spans [k, k + 1) and is pixel k + 1 in VOC."""
    return (
        min(max(math.floor(b.x_min) + 1, 1), w),
        min(max(math.floor(b.y_min) + 1, 1), h),
        min(max(math.ceil(b.x_max), 1), w),
        min(max(math.ceil(b.y_max), 1), h),
    )


def voc_xml(
    name: str, w: int, h: int, boxes: list[Box], folder: str, *, database: str = "swarmdock-sim"
) -> str:
    root = ET.Element("annotation")
    ET.SubElement(root, "folder").text = folder
    ET.SubElement(root, "filename").text = name
    ET.SubElement(root, "path").text = name
    ET.SubElement(ET.SubElement(root, "source"), "database").text = database
    size = ET.SubElement(root, "size")
    for tag, size_val in (("width", w), ("height", h), ("depth", 3)):
        ET.SubElement(size, tag).text = str(size_val)
    ET.SubElement(root, "segmented").text = "0"
    for b in boxes:
        obj = ET.SubElement(root, "object")
        ET.SubElement(obj, "name").text = b.name
        ET.SubElement(obj, "pose").text = "Unspecified"
        corners = voc_corners(b, w, h)
        touches = b.x_min <= 0 or b.y_min <= 0 or b.x_max >= w or b.y_max >= h
        ET.SubElement(obj, "truncated").text = "1" if touches else "0"
        ET.SubElement(obj, "difficult").text = "1" if b.difficult else "0"
        if b.distance_m is not None:
            ET.SubElement(obj, "distance_m").text = f"{b.distance_m:g}"
        bb = ET.SubElement(obj, "bndbox")
        for tag, val in zip(("xmin", "ymin", "xmax", "ymax"), corners, strict=True):
            ET.SubElement(bb, tag).text = str(val)
    ET.indent(root, "\t")
    return ET.tostring(root, encoding="unicode")


def split_of(index: int) -> str:
    """The split of the ``index``-th image: 80 % train, 10 % val, 10 % test, interleaved (so a
    short set still has all three)."""
    return {8: "val", 9: "test"}.get(index % 10, "train")


def write(
    out: Path,
    count: int,
    seed: int,
    fmt: str,
    *,
    progress: bool = True,
    source: str = "twin",
    mounting: m.Mounting = m.Mounting.UPRIGHT,
    slabs: int = 0,
) -> int:
    """Write a dataset; return the number of images written (``slabs``: the lake camera's
    floating boards and pucks, up to this many a frame).

    VOC as LabelImg writes it (JPEGImages/, Annotations/, ImageSets/Main/{train,val,trainval,
    test}.txt and the per-class lists). YOLO as Ultralytics reads it (images/<split>/,
    labels/<split>/ with five columns, data.yaml; the test split is folded into val); whether a
    box is *difficult* (too small to count) goes into a side file labels/<split>/<stem>.difficult,
    one 0 / 1 per label line, which YOLO tools ignore and our reader uses."""
    if fmt not in ("voc", "yolo"):
        raise ToolError(f"unknown format {fmt!r}: voc or yolo")
    splits: dict[str, list[str]] = {"train": [], "val": [], "test": []}
    present: dict[str, bool] = {}
    if source not in SOURCES:
        raise ToolError(f"unknown source {source!r}: {' or '.join(SOURCES)}")
    frames = (
        generate(count, seed, progress=progress)
        if source == "twin"
        else generate_lake(
            count, seed, mounting=mounting, progress=progress, source=source, slabs=slabs
        )
    )
    for i, (raw, boxes, quality) in enumerate(frames):
        stem = f"{seed:06d}_{i:06d}"
        split = split_of(i)
        h, w = raw.shape[:2]
        if fmt == "voc":
            img_dir, ann_dir = out / "JPEGImages", out / "Annotations"
        else:
            sub = "train" if split == "train" else "val"
            img_dir, ann_dir = out / "images" / sub, out / "labels" / sub
        img_dir.mkdir(parents=True, exist_ok=True)
        ann_dir.mkdir(parents=True, exist_ok=True)
        (img_dir / f"{stem}.jpg").write_bytes(encode_jpeg(raw, quality))
        if fmt == "voc":
            (ann_dir / f"{stem}.xml").write_text(voc_xml(f"{stem}.jpg", w, h, boxes, img_dir.name))
        else:
            lines = [
                f"0 {(b.x_min + b.x_max) / 2 / w:.6f} {(b.y_min + b.y_max) / 2 / h:.6f} "
                f"{(b.x_max - b.x_min) / w:.6f} {(b.y_max - b.y_min) / h:.6f}"
                for b in boxes
            ]
            (ann_dir / f"{stem}.txt").write_text("".join(line + "\n" for line in lines))
            flags = "".join(("1" if b.difficult else "0") + "\n" for b in boxes)
            (ann_dir / f"{stem}.difficult").write_text(flags)
        splits[split].append(stem)
        present[stem] = any(not b.difficult for b in boxes)
    info: dict[str, object] = {
        "source": source,
        "mounting": "cw90" if source == "twin" else mounting.value,
    }
    if slabs:
        info["slabs"] = slabs
    (out / INFO_FILE).write_text(json.dumps({**info, "seed": seed, "count": count}) + "\n")
    if fmt == "voc":
        write_voc_lists(out, splits, present)
    else:
        (out / "data.yaml").write_text(
            "# the camera twin's aMussel caps (swarmdock dataset); no `path:`, so the splits are\n"
            "# found beside this file wherever the folder is moved\n"
            "train: images/train\nval: images/val\n"
            f"nc: 1\nnames:\n  0: {CLASS_NAME}\n"
        )
    return sum(len(v) for v in splits.values())


def write_voc_lists(out: Path, splits: dict[str, list[str]], present: dict[str, bool]) -> None:
    """VOC's ImageSets/Main lists: each split, trainval, and the per-class ones (1: a cap)."""
    sets = out / "ImageSets" / "Main"
    sets.mkdir(parents=True, exist_ok=True)
    lists = {**splits, "trainval": splits["train"] + splits["val"]}
    for name, stems in lists.items():
        (sets / f"{name}.txt").write_text("".join(n + "\n" for n in stems))
        (sets / f"{CLASS_NAME}_{name}.txt").write_text(
            "".join(f"{n} {' 1' if present[n] else '-1'}\n" for n in stems)
        )


class DatasetError(ToolError, ValueError):
    """A dataset folder or annotation file that cannot be read; the message names the file."""


def info(root: Path) -> dict[str, object]:
    """What a generated set says of itself (source, mounting), or {} for a set from elsewhere."""
    path = root / INFO_FILE
    if not path.is_file():
        return {}
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{path}: not readable JSON: {exc}") from None
    if not isinstance(doc, dict):
        raise DatasetError(f"{path}: expected a JSON object")
    return doc


def read(root: Path) -> list[Sample]:
    """Read a VOC (``Annotations/`` + ``JPEGImages/``) or YOLO (``labels/[<split>/]`` +
    ``images/[<split>/]``) set, every split, in the order the images were made (by name).

    A YOLO label file may have a ``.difficult`` side file (one 0 / 1 per line); an older sixth
    column ``1`` is still read as difficult."""
    if (root / "Annotations").is_dir():
        return [_read_voc(p, root) for p in sorted((root / "Annotations").glob("*.xml"))]
    if (root / "labels").is_dir():
        labels = sorted((root / "labels").rglob("*.txt"), key=lambda p: (p.stem, str(p)))
        return [_read_yolo(p, root) for p in labels]
    raise DatasetError(f"{root}: neither a VOC (Annotations/) nor a YOLO (labels/) dataset")


def _read_voc(path: Path, root: Path) -> Sample:
    try:
        tree = ET.parse(path).getroot()
        fname = tree.findtext("filename") or path.with_suffix(".jpg").name
        w, h = int(tree.findtext("size/width") or 0), int(tree.findtext("size/height") or 0)
        boxes = [
            Box(  # 1-based inclusive pixel corners back to 0-based edges
                float(o.findtext("bndbox/xmin") or 1) - 1.0,
                float(o.findtext("bndbox/ymin") or 1) - 1.0,
                float(o.findtext("bndbox/xmax") or 0),
                float(o.findtext("bndbox/ymax") or 0),
                difficult=(o.findtext("difficult") or "0").strip() == "1",
                name=o.findtext("name") or "",
                distance_m=float(o.findtext("distance_m") or "nan"),
            )
            for o in tree.findall("object")
        ]
    except (ET.ParseError, ValueError) as exc:
        raise DatasetError(f"{path}: bad VOC annotation: {exc}") from None
    boxes = [
        b if b.distance_m == b.distance_m else replace(b, distance_m=None)  # NaN: not given
        for b in boxes
    ]
    return Sample(root / "JPEGImages" / fname, w, h, [b for b in boxes if b.name == CLASS_NAME])


def _read_yolo(path: Path, root: Path) -> Sample:
    images = root / "images" / path.parent.relative_to(root / "labels")
    img = next(
        (
            images / (path.stem + ext)
            for ext in (".jpg", ".png", ".jpeg")
            if (images / (path.stem + ext)).exists()
        ),
        None,
    )
    if img is None:
        raise DatasetError(f"{path}: no image {path.stem}.jpg/.png in {images}")
    side = path.with_suffix(".difficult")
    flags = side.read_text().split() if side.exists() else []
    full = cv2.imread(str(img))
    if full is None:
        raise DatasetError(f"{img}: not a readable image")
    h, w = full.shape[:2]
    boxes: list[Box] = []
    labels = [(n, line) for n, line in enumerate(path.read_text().splitlines(), 1) if line.split()]
    for k, (n, line) in enumerate(labels):
        parts = line.split()
        try:
            cls, cx, cy, bw, bh = int(parts[0]), *map(float, parts[1:5])
        except (ValueError, TypeError):
            raise DatasetError(f"{path}:{n}: expected 'class cx cy w h', got {line!r}") from None
        if cls != 0:
            continue
        boxes.append(
            Box(
                (cx - bw / 2) * w,
                (cy - bh / 2) * h,
                (cx + bw / 2) * w,
                (cy + bh / 2) * h,
                difficult=flags[k] == "1" if k < len(flags) else parts[5:6] == ["1"],
            )
        )
    return Sample(img, w, h, boxes)


def entry(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="swarmdock dataset",
        description="Write a labelled set of frames with domain randomisation: from the camera "
        "twin (raw, sideways, as the docking simulator's camera sees them) or from the lake "
        "camera (a second renderer sharing no code with the twin: physically based water, "
        "random mast, tilt, roll and lens; world-upright unless --mounting turns it) or from "
        "the harbour camera (a third, for evaluation only: no detector trains on it, so its "
        "figures are cross-domain; shares no code with either). Pascal VOC "
        "as LabelImg writes it "
        "(JPEGImages/, Annotations/, ImageSets/Main/ with train / val / trainval / test) or YOLO "
        "as Ultralytics reads it (images/ and labels/ per split, data.yaml, five columns; "
        "difficult boxes in .difficult side files).",
    )
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--count", type=int, default=1000, help="number of images")
    parser.add_argument("--seed", type=int, default=0, help="random seed (sets are reproducible)")
    parser.add_argument("--format", choices=["voc", "yolo"], default="voc")
    parser.add_argument(
        "--source", choices=SOURCES, default="twin", help="which renderer (default: twin)"
    )
    parser.add_argument(
        "--mounting",
        choices=[x.value for x in m.Mounting],
        default="upright",
        help="lake and harbour sources: how the written frames are mounted (default upright)",
    )
    parser.add_argument(
        "--video",
        action="store_true",
        help="lake and harbour sources: write one approach video of --count frames (approach.avi, "
        "10 frames/s), its per-frame truth (truth.csv: frame_index, visible, ex, ey, "
        "distance_m), the IMU's log (imu.csv) and the camera's calibration (vehicle.toml) "
        "instead of stills; `swarmdock replay` reads them all",
    )
    parser.add_argument(
        "--slabs",
        type=int,
        default=0,
        metavar="N",
        help="lake source, stills: up to N floating boards and pucks a frame besides the other "
        "distractors (red-brown to orange, wide and flat: the network's look-alikes; default 0, "
        "the frames as before they existed)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    if args.count <= 0:
        parser.error("--count must be positive")
    if args.slabs < 0 or (args.slabs and (args.source != "lake" or args.video)):
        parser.error("--slabs N: 0 or more, for --source lake stills")
    make_dir(parser, args.out, "--out")  # before any frame is rendered
    try:
        return _write(args, parser)
    except OSError as exc:  # the disk filled, the folder went away
        print(f"swarmdock dataset: writing {args.out} failed: {exc}", file=sys.stderr)
        return 1


def _write(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    if args.video:
        if args.source == "twin":
            parser.error("--video needs --source lake or harbour")
        try:
            video, truth = write_lake_video(
                args.out,
                args.count,
                args.seed,
                mounting=m.Mounting(args.mounting),
                progress=not args.quiet,
                source=args.source,
            )
        except ToolError as exc:
            parser.error(str(exc))
        print(f"wrote {video}, {truth}, imu.csv and vehicle.toml", file=sys.stderr)
        return 0
    if args.source == "twin" and args.mounting != "upright":
        parser.error("--mounting is for --source lake or harbour (the twin's frames are cw90)")
    n = write(
        args.out,
        args.count,
        args.seed,
        args.format,
        progress=not args.quiet,
        source=args.source,
        mounting=m.Mounting(args.mounting),
        slabs=args.slabs,
    )
    print(f"wrote {n} images ({args.format}) to {args.out}", file=sys.stderr)
    return 0
