"""``swarmdock replay VIDEO``: the perception and fusion of the vehicle on a recording, as fast
as the machine allows and in lockstep (every frame through both detectors and the filter, none
dropped), with per-detector and fused figures against a per-frame truth when one is given, and
without one what each part found (:func:`summary`: each detector's frames, both and how far
apart, the fused track's first and longest valid run, why it was not valid).

It runs the services' own cores (hue detector, ONNX detector, the fusion service's
``FusionCycler``) on the file's frames at their media time, so the result is the one the running
services would give with unlimited CPU; latency is the running stack's business (``bench all``).

Truth CSV: a header row with at least ``frame_index``, ``visible``, ``ex``, ``ey`` (others are
ignored); ``ex`` / ``ey`` normalised (-1..1), world-upright, as the detectors report them;
``visible`` 1 / 0 (or true / false, yes / no). An optional ``distance_m`` (the cap's distance from the
camera) adds the time to acquire once the cap is visible within 5 m (issue 12's target).

IMU CSV (what the aPad's IMU logged beside the video): a header row with at least ``time_s``
(on the video's media timeline), ``roll_rad``, ``pitch_rad``, ``yaw_rate_radps``, one row per
sample, in time order, in the twin's signs (pitch positive tilts the camera looking ahead down,
roll positive turns the upright image clockwise, the yaw rate clockwise positive as NED's).
With it the fusion undoes the wave pitch and roll and moves its track by the aPad's own turn,
as the running service does with the live IMU; and the replay checks the log's signs against
the detections' motion (``imu_check`` in the JSON, a line before the table, a warning when a
sign looks turned: :mod:`swarmdock.services.fusion.imu_signs`, as the service does live).

Vehicle file (``--config``): the fusion service's section of the aPad's vehicle file (its camera
calibration, its filter settings) replaces the twin's defaults.

Recording (``--rrd FILE``): a rerun recording of the replay, on the file's ``frame`` and
``media_time`` timelines: each frame turned world-upright (``camera/image``, JPEG) with the hue
and nn boxes and the fused track on it (``camera/image/{hue,nn,track}``, the shore dashboard's
colours), the truth's point when one is given (``camera/image/truth``), and the offsets over
time (``image_coords/{hue,nn,track,truth}/{ex,ey}``), with the figures against the truth as
printed (``replay/figures``). It carries its layout (``dashboards.blueprints.replay``): open it
with ``rerun FILE``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import re
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import rerun as rr
from rich.console import Console
from rich.progress import Progress
from rich.table import Table

from swarmdock.dashboards import blueprints
from swarmdock.dashboards.recorder import TRACK_COLOUR, detector_box
from swarmdock.edge.mounting import upright
from swarmdock.runtime.errors import SettingsError
from swarmdock.runtime.frames import detection_fields, encode_jpeg
from swarmdock.runtime.settings import load
from swarmdock.schemas import imaging
from swarmdock.schemas import messages as m
from swarmdock.services.fusion.config import FusionSettings, make_cycler
from swarmdock.services.fusion.filter import level_seen
from swarmdock.services.hue.config import HueSettings
from swarmdock.services.hue.detector import HueDetector
from swarmdock.services.hue.params import HueParams
from swarmdock.services.nn.config import NnSettings, persist_frames_problem
from swarmdock.services.nn.detector import OnnxDetector, StreamDetector
from swarmdock.services.nn.params import SHIPPED_MODEL, SHIPPED_VERIFIER
from swarmdock.tools.argcheck import make_dir
from swarmdock.tools.errors import ToolError

#: the nn service's default (its setting ``persist_frames``)
PERSIST_FRAMES: int = NnSettings.model_fields["persist_frames"].default


@dataclass(frozen=True)
class Truth:
    visible: bool
    ex: float
    ey: float
    #: the cap's distance from the camera, NaN when the file has no ``distance_m`` column
    distance_m: float = math.nan


def _csv_rows(path: Path, need: tuple[str, ...]) -> list[dict[str, str]]:
    """A CSV file's rows, refused with the file and the reason when unreadable, empty or
    missing one of the ``need`` columns."""
    try:
        with path.open(newline="") as f:
            rows = list(csv.DictReader(f))
    except OSError as exc:
        raise ToolError(f"{path}: cannot read: {exc.strerror}") from None
    if not rows:
        raise ToolError(f"{path}: no rows")
    missing = set(need) - set(rows[0])
    if missing:
        raise ToolError(f"{path}: missing column(s) {', '.join(sorted(missing))}")
    return rows


def read_truth(path: Path) -> dict[int, Truth]:
    """The per-frame truth; a clear error naming the file, row and column when it is wrong."""
    rows = _csv_rows(path, ("frame_index", "visible", "ex", "ey"))
    out: dict[int, Truth] = {}
    for n, row in enumerate(rows, 2):
        try:
            said = row["visible"].strip().lower()
            if said not in ("1", "true", "yes", "0", "false", "no"):
                raise ValueError(f"visible={row['visible']!r}: 1 / 0, true / false or yes / no")
            visible = said in ("1", "true", "yes")
            ex = float(row["ex"]) if row["ex"].strip() else math.nan
            ey = float(row["ey"]) if row["ey"].strip() else math.nan
            dist = (row.get("distance_m") or "").strip()
            out[int(row["frame_index"])] = Truth(visible, ex, ey, float(dist) if dist else math.nan)
        except (ValueError, AttributeError) as exc:
            raise ToolError(f"{path}:{n}: {exc}") from None
    return out


@dataclass(frozen=True)
class ImuRow:
    time_s: float
    roll_rad: float
    pitch_rad: float
    yaw_rate_radps: float


def read_imu(path: Path) -> list[ImuRow]:
    """The IMU log; a clear error naming the file, row and column when it is wrong."""
    need = ("time_s", "roll_rad", "pitch_rad", "yaw_rate_radps")
    rows = _csv_rows(path, need)
    out: list[ImuRow] = []
    for n, row in enumerate(rows, 2):
        try:
            values = [float(row[c]) for c in need]
        except (ValueError, TypeError) as exc:
            raise ToolError(f"{path}:{n}: {exc}") from None
        if not all(math.isfinite(v) for v in values):
            raise ToolError(f"{path}:{n}: not a finite number")
        if out and values[0] < out[-1].time_s:
            raise ToolError(f"{path}:{n}: time_s goes back ({values[0]} after {out[-1].time_s})")
        out.append(ImuRow(*values))
    return out


def _det(d: m.Detection | None) -> dict[str, Any] | None:
    if d is None or not d.detected:
        return None
    box = d.box.model_dump() if d.box is not None else None
    return {"ex": d.ex_norm, "ey": d.ey_norm, "score": d.score, "box": box}


class FusionReplay:
    """The fusion service's core on one recording's detections, frame by frame, with the IMU's
    log as the service has it: what :func:`replay` runs behind the detectors, and what
    :func:`refuse` runs again on detections kept from a replay (``bench fusion``)."""

    def __init__(
        self,
        fps: float,
        *,
        fusion: FusionSettings | None = None,
        imu: list[ImuRow] | None = None,
        condition: m.WaterCondition = m.WaterCondition.CALM,
    ) -> None:
        settings = fusion or FusionSettings()
        self.fps = fps
        self.cycler = make_cycler(
            settings.model_copy(update={"pitch_compensation": imu is not None})
        )
        self.cycler.set_condition(condition)
        self._imu = imu is not None
        self._imu_left = list(imu or [])[::-1]  # popped from the end, oldest first

    def frame(self, index: int, dets: Mapping[str, m.Detection]) -> dict[str, Any]:
        """Frame ``index``'s detections (stamped at its media time) through the fusion: the
        frame's entry of :func:`replay`."""
        t_ns = frame_ns(index, self.fps)
        cycler = self.cycler
        # the IMU as the service has it when this frame's detections come: up to a sample
        # past the frame (the live IMU runs ahead of the detectors)
        while self._imu_left and self._imu_left[-1].time_s <= index / self.fps + 0.06:
            row = self._imu_left.pop()
            cycler.imu(
                int(round(row.time_s * 1e9)) + 1,
                roll_rad=row.roll_rad,
                pitch_rad=row.pitch_rad,
                yaw_rate_radps=row.yaw_rate_radps,
            )
        for det in dets.values():
            cycler.detection(det, now_ns=t_ns)
        est = next((e for e in cycler.due(t_ns) if e.t_ns == t_ns), None)
        cycler.check_imu()
        att = cycler.attitude.camera_attitude(t_ns, 0.0) if self._imu else None
        return {
            "frame": index,
            "track_valid": bool(est and est.valid),
            "track_reason": est.reason if est else "no cycle",
            "ex": est.ex_norm if est and est.valid else None,
            "ey": est.ey_norm if est and est.valid else None,
            # the fused ex / ey are a level camera's (the wave pitch, and the roll when
            # ``camera_roll_rad`` is set, undone) when this is set
            "camera_pitch_rad": att[0] if att else None,
            "camera_roll_rad": att[1] if att and cycler.roll_compensation else None,
            "hue": _det(dets.get("hue")),
            "nn": _det(dets.get("nn")),
        }

    def counts(self) -> dict[str, Any]:
        """The fusion's counts, as the service's status has them; with the IMU's log, its
        ``imu_check`` too (the status' check of the log's signs, on every frame's detections)."""
        cycler = self.cycler
        out: dict[str, Any] = {
            **cycler.filt.counts,
            "pitch_compensated": cycler.compensated,
            "yaw_compensated": cycler.yaw_compensated,
            "imu_implausible": cycler.imu_implausible,
            "self_masked": cycler.masked,
        }
        if self._imu and cycler.imu_signs is not None:
            out["imu_check"] = cycler.imu_signs.report(fresh=True)
        return out


def fusion_settings(config: Path) -> FusionSettings:
    """The fusion section of a vehicle file (its camera calibration, its filter), or
    :class:`ToolError` saying what is wrong with it."""
    try:
        return load(FusionSettings, file=config, environ={}, service="fusion")
    except SettingsError as exc:
        raise ToolError(str(exc)) from None


def hue_params_of(config: Path) -> HueParams:
    """The hue detector's parameters in a vehicle file (``[services.hue.params]``, as
    ``calibrate-hue`` writes them), or :class:`ToolError` saying what is wrong with it."""
    try:
        return load(HueSettings, file=config, environ={}, service="hue").params
    except SettingsError as exc:
        raise ToolError(str(exc)) from None


def frame_ns(index: int, fps: float) -> int:
    """A file's frame ``index`` on its media timeline (never 0)."""
    return int(round(index / fps * 1e9)) + 1


def replay(
    video: Path,
    *,
    mounting: m.Mounting,
    model: Path = SHIPPED_MODEL,
    verifier: Path | None = SHIPPED_VERIFIER,
    condition: m.WaterCondition = m.WaterCondition.CALM,
    progress: bool = True,
    fusion: FusionSettings | None = None,
    imu: list[ImuRow] | None = None,
    on_frame: Callable[[np.ndarray, float, dict[str, Any]], None] | None = None,
    detections: list[dict[str, m.Detection]] | None = None,
    persist_frames: int = PERSIST_FRAMES,
    hue_params: HueParams | None = None,
) -> tuple[list[dict[str, Any]], float, dict[str, Any]]:
    """One entry per frame of the file, in order (see the module doc), the file's frame rate and
    the fusion's counts (as the service's status has them). ``fusion``: the service's settings
    (default: the twin's); ``imu``: the IMU's log; ``verifier``: the nn's second look (None:
    the detector alone); ``on_frame(image, fps, entry)``: called with each frame as it is
    replayed (a recording); ``detections``: each frame's detections are appended to it (to
    fuse again with :func:`refuse`); ``persist_frames``: the nn service's setting (0: each
    frame's own decision, as on stills); ``hue_params``: the hue detector's (default: the
    service's defaults)."""
    cap = cv2.VideoCapture(str(video))
    if not cap.isOpened():
        raise ToolError(f"{video}: cannot open as a video")
    fps = cap.get(cv2.CAP_PROP_FPS) or 10.0
    total = int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) or None

    def read() -> Iterator[np.ndarray]:
        while True:
            ok, img = cap.read()
            if not ok:
                return
            yield np.asarray(img, np.uint8)

    try:
        with Progress(disable=not progress, transient=True) as bar:
            task = bar.add_task(f"replaying {video.name}", total=total)
            frames, counts = replay_frames(
                read(),
                fps,
                mounting=mounting,
                detectors=ReplayDetectors(
                    model=model,
                    verifier=verifier,
                    persist_frames=persist_frames,
                    hue_params=hue_params,
                ),
                condition=condition,
                fusion=fusion,
                imu=imu,
                on_frame=on_frame,
                detections=detections,
                advance=lambda: bar.advance(task),
            )
    finally:
        cap.release()
    if not frames:
        raise ToolError(f"{video}: no frames could be read")
    return frames, fps, counts


class ReplayDetectors:
    """The two detectors as the services run them (the network with its persistence), loaded
    once and used for one frame sequence at a time (:meth:`fresh`: the persistence's memory
    of the sequence before forgotten)."""

    def __init__(
        self,
        *,
        model: Path = SHIPPED_MODEL,
        verifier: Path | None = SHIPPED_VERIFIER,
        persist_frames: int = PERSIST_FRAMES,
        hue_params: HueParams | None = None,
    ) -> None:
        self.hue = HueDetector(hue_params)
        self._onnx = OnnxDetector(model, verifier=verifier)
        self._persist_frames = persist_frames
        self.nn = StreamDetector(self._onnx, persist_frames)

    def fresh(self) -> ReplayDetectors:
        """These detectors with nothing remembered of an earlier sequence (the hue detector
        keeps nothing between frames; the network's persistence does)."""
        self.nn = StreamDetector(self._onnx, self._persist_frames)
        return self


def replay_frames(
    images: Iterable[np.ndarray],
    fps: float,
    *,
    mounting: m.Mounting,
    detectors: ReplayDetectors,
    condition: m.WaterCondition = m.WaterCondition.CALM,
    fusion: FusionSettings | None = None,
    imu: list[ImuRow] | None = None,
    on_frame: Callable[[np.ndarray, float, dict[str, Any]], None] | None = None,
    detections: list[dict[str, m.Detection]] | None = None,
    advance: Callable[[], object] | None = None,
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """:func:`replay`'s work on any sequence of frames (BGR, as the camera gives them) at
    ``fps``: each frame's entry, and the fusion's counts. ``advance``: called after each
    frame (a progress bar)."""
    hue, nn = detectors.hue, detectors.nn
    fuser = FusionReplay(fps, fusion=fusion, imu=imu, condition=condition)
    frames: list[dict[str, Any]] = []
    for index, image in enumerate(images):
        t_ns = frame_ns(index, fps)
        h, w = image.shape[:2]
        header = m.FrameHeader(
            sender_id="replay/camera",
            capture_ns=t_ns,
            publish_ns=t_ns,
            camera_id="replay",
            seq=index,
            channel="rgb",
            encoding=m.ImageEncoding.BGR8,
            width_px=w,
            height_px=h,
            mounting=mounting,
            pan_angle_rad=0.0,
            pan_moving=False,
            dock_index=0,
            source_index=index,
            media_time_s=index / fps,
        )
        stamp: dict[str, Any] = {"sender_id": "replay", "capture_ns": t_ns, "publish_ns": t_ns}
        dets = {}
        persisted = nn.persisted
        for name, source, detect in (
            ("hue", m.DetectionSource.HUE, partial(hue.detect, image, mounting)),
            ("nn", m.DetectionSource.NN, partial(nn.detect, image, mounting, capture_ns=t_ns)),
        ):
            t0 = time.perf_counter()
            found = detect()
            fields = detection_fields(source, header, found, time.perf_counter() - t0)
            dets[name] = m.Detection(**stamp, **fields)
        if detections is not None:
            detections.append(dets)
        frames.append(fuser.frame(index, dets))
        # the network's detection is a box its verifier doubted, on a vouched run
        frames[-1]["nn_persisted"] = nn.persisted > persisted
        if on_frame is not None:
            on_frame(image, fps, frames[-1])
        if advance is not None:
            advance()
    return frames, fuser.counts()


def refuse(
    detections: list[dict[str, m.Detection]],
    fps: float,
    *,
    fusion: FusionSettings | None = None,
    imu: list[ImuRow] | None = None,
    condition: m.WaterCondition = m.WaterCondition.CALM,
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """The fusion alone, again, on a replay's detections (``detections`` of :func:`replay`,
    each frame's in the file's order): the entries and counts :func:`replay` would give with
    these settings, less each entry's ``nn_persisted`` (the detector's, not in a detection)."""
    fuser = FusionReplay(fps, fusion=fusion, imu=imu, condition=condition)
    return [fuser.frame(i, dets) for i, dets in enumerate(detections)], fuser.counts()


def _rmse(errors: Iterable[float]) -> float | None:
    e = list(errors)
    return math.sqrt(sum(x * x for x in e) / len(e)) if e else None


def fused_vs_best(per_frame: Mapping[str, Mapping[int, tuple[float, float]]]) -> dict[str, Any]:
    """The fused track against the best single detector (the lower RMSE of ex over its own
    detections) on the frames where both have a position: the issue's "<= 0.8x the best
    detector on the same frames". The track's RMSE over all its frames also counts the frames
    it coasts through, which no detector is scored on."""
    rmses = {s: _rmse(e[0] for e in per_frame[s].values()) for s in ("hue", "nn")}
    scored = {s: r for s, r in rmses.items() if r is not None}
    if not scored:
        return {
            "detector": None,
            "frames": 0,
            "detector_rmse_ex": None,
            "fused_rmse_ex": None,
            "ratio": None,
        }
    best = min(scored, key=lambda s: (scored[s], s))
    both = sorted(set(per_frame[best]) & set(per_frame["fused"]))
    det = _rmse(per_frame[best][i][0] for i in both)
    fused = _rmse(per_frame["fused"][i][0] for i in both)
    return {
        "detector": best,
        "frames": len(both),
        "detector_rmse_ex": det,
        "fused_rmse_ex": fused,
        "ratio": fused / det if det and fused is not None else None,
    }


def figures(
    frames: list[dict[str, Any]],
    truth: dict[int, Truth],
    fps: float,
    *,
    fusion: FusionSettings | None = None,
) -> dict[str, Any]:
    """Per source (hue, nn, fused): RMSE of ex and ey where both the source and the truth have
    the cap, the share of visible frames it found, how often it claimed a cap while none was in
    view, and (fused) the time to acquire after the cap first became visible. Where the fusion
    undid the wave pitch (a frame's ``camera_pitch_rad``), its ey is compared with the truth's
    as the same level camera would have seen it (``fusion``: its focal length and image)."""
    cam = fusion or FusionSettings()
    out: dict[str, Any] = {"frames": len(frames), "visible_frames": 0}
    visible = [f for f in frames if f["frame"] in truth and truth[f["frame"]].visible]
    empty = [f for f in frames if f["frame"] in truth and not truth[f["frame"]].visible]
    out["visible_frames"], out["empty_frames"] = len(visible), len(empty)

    def pick(f: dict[str, Any], source: str) -> tuple[float, float] | None:
        if source == "fused":
            return (f["ex"], f["ey"]) if f["track_valid"] else None
        d = f[source]
        return (d["ex"], d["ey"]) if d else None

    per_frame: dict[str, dict[int, tuple[float, float]]] = {}
    for source in ("hue", "nn", "fused"):
        errs = per_frame[source] = {}
        found = 0
        for f in visible:
            p = pick(f, source)
            if p is None:
                continue
            found += 1
            t = truth[f["frame"]]
            if not math.isnan(t.ex):
                ex, ey = t.ex, t.ey
                if source == "fused" and f.get("camera_pitch_rad") is not None:
                    ex, ey = level_seen(
                        ex,
                        ey,
                        f["camera_pitch_rad"],
                        f.get("camera_roll_rad"),
                        focal_px=cam.focal_px,
                        up_width_px=cam.up_width_px,
                        up_height_px=cam.up_height_px,
                    )
                errs[f["frame"]] = (p[0] - ex, p[1] - ey)
        false = sum(1 for f in empty if pick(f, source) is not None)
        out[source] = {
            "rmse_ex": _rmse(e[0] for e in errs.values()),
            "rmse_ey": _rmse(e[1] for e in errs.values()),
            "found_visible": found,
            "claimed_while_empty": false,
        }
    out["fused_vs_best"] = fused_vs_best(per_frame)
    out["fused"]["acquire_s"] = _acquire_s(frames, [f["frame"] for f in visible], fps)
    near = [f["frame"] for f in visible if truth[f["frame"]].distance_m <= ACQUIRE_WITHIN_M]
    if any(not math.isnan(truth[f["frame"]].distance_m) for f in visible):
        out["fused"]["acquire_within_5m_s"] = _acquire_s(frames, near, fps)
    return out


#: issue 12: "acquires within 2 s of the cap becoming visible within 5 m"
ACQUIRE_WITHIN_M = 5.0


def _acquire_s(frames: list[dict[str, Any]], visible: list[int], fps: float) -> float | None:
    """From the first of the ``visible`` frames to the first valid track at or after it."""
    if not visible:
        return None
    first = min(visible)
    acquired = next((f["frame"] for f in frames if f["frame"] >= first and f["track_valid"]), None)
    return (acquired - first) / fps if acquired is not None else None


#: the truth's marker on the image and its series: white, under everything else
TRUTH_COLOUR = [255, 255, 255]


class ReplayRecording:
    """The replay's rerun recording (module doc), written a frame at a time as the replay
    reads the file, so the images are decoded once and none is kept."""

    def __init__(
        self,
        out: Path,
        *,
        mounting: m.Mounting,
        truth: Mapping[int, Truth] | None = None,
        jpeg_quality: int = 80,
    ) -> None:
        self.rec = rr.RecordingStream("swarmdock-replay")
        self.rec.save(str(out), default_blueprint=blueprints.replay())
        self.mounting, self.truth, self.quality = mounting, truth, jpeg_quality
        self.frames = 0

    def add(self, image: np.ndarray, fps: float, f: Mapping[str, Any]) -> None:
        """One frame of the file (raw, as mounted), the file's frame rate and the frame's entry
        of the replay's ``frames`` (``replay``'s ``on_frame``)."""
        rec, up = self.rec, upright(image, self.mounting)
        size = (up.shape[1], up.shape[0])
        rec.set_time("frame", sequence=int(f["frame"]))
        rec.set_time("media_time", duration=f["frame"] / fps)
        rec.log(
            "camera/image",
            rr.EncodedImage(
                contents=encode_jpeg(np.ascontiguousarray(up), self.quality),
                media_type="image/jpeg",
            ),
        )
        for name in ("hue", "nn"):
            d = f[name]
            if d is None or d["box"] is None:
                rec.log(f"camera/image/{name}", rr.Clear(recursive=False))
                continue
            b = d["box"]
            x0, y0 = imaging.norm_to_upright_px(b["x_min"], b["y_max"], *size)
            x1, y1 = imaging.norm_to_upright_px(b["x_max"], b["y_min"], *size)
            rec.log(f"camera/image/{name}", detector_box(name, (x0, y0, x1, y1), d["score"]))
            rec.log(f"image_coords/{name}/ex", rr.Scalars(d["ex"]))
            rec.log(f"image_coords/{name}/ey", rr.Scalars(d["ey"]))
        self._point(
            "track", (f["ex"], f["ey"]) if f["track_valid"] else None, 6.0, TRACK_COLOUR, size
        )
        if self.truth is not None:
            t = self.truth.get(f["frame"])
            seen = t is not None and t.visible and math.isfinite(t.ex) and math.isfinite(t.ey)
            self._point(
                "truth", (t.ex, t.ey) if t is not None and seen else None, 3.0, TRUTH_COLOUR, size
            )
        self.frames += 1

    def _point(
        self,
        name: str,
        at: tuple[float, float] | None,
        radius_px: float,
        colour: list[int],
        size: tuple[int, int],
    ) -> None:
        if at is None:
            self.rec.log(f"camera/image/{name}", rr.Clear(recursive=False))
            return
        self.rec.log(
            f"camera/image/{name}",
            rr.Points2D([imaging.norm_to_upright_px(*at, *size)], radii=radius_px, colors=[colour]),
        )
        self.rec.log(f"image_coords/{name}/ex", rr.Scalars(at[0]))
        self.rec.log(f"image_coords/{name}/ey", rr.Scalars(at[1]))

    def add_figures(self, fig: dict[str, Any]) -> None:
        """The figures against the truth, as the replay prints them (``replay/figures``)."""
        self.rec.log(
            "replay/figures",
            rr.TextDocument(figures_markdown(fig), media_type=rr.MediaType.MARKDOWN),
            static=True,
        )

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()


#: the reasons for a track not valid that the summary names (the rest are counted as "other")
SUMMARY_REASONS = 5


def summary(frames: list[dict[str, Any]], fps: float) -> dict[str, Any]:
    """What a replay shows without a truth (a user's own recording): per detector, the frames it
    found something in; both, and how far apart they were (normalised image units, median);
    the fused track's valid frames, the first (index and media time) and the longest valid
    run; and why the track was not valid, by reason (its counts as N), the commonest first."""
    found = {s: [f for f in frames if f[s] is not None] for s in ("hue", "nn")}
    both = [f for f in frames if f["hue"] is not None and f["nn"] is not None]
    apart = sorted(
        math.hypot(f["hue"]["ex"] - f["nn"]["ex"], f["hue"]["ey"] - f["nn"]["ey"]) for f in both
    )
    valid = [f["frame"] for f in frames if f["track_valid"]]
    longest = run = 0
    last = None
    for k in valid:
        run = run + 1 if last is not None and k == last + 1 else 1
        longest, last = max(longest, run), k
    reasons: dict[str, int] = {}
    for f in frames:
        if not f["track_valid"]:
            # a reason's counts vary ("3/6 detections in a row"): one line for all of them
            why = re.sub(r"\d+", "N", f["track_reason"])
            reasons[why] = reasons.get(why, 0) + 1
    ranked = sorted(reasons.items(), key=lambda kv: -kv[1])
    named = dict(ranked[:SUMMARY_REASONS])
    if len(ranked) > SUMMARY_REASONS:
        named["other"] = sum(n for _r, n in ranked[SUMMARY_REASONS:])
    return {
        "frames": len(frames),
        "found": {s: len(v) for s, v in found.items()},
        "found_by_both": len(both),
        "apart_median_norm": round(apart[len(apart) // 2], 4) if apart else None,
        "track_valid": len(valid),
        "first_valid_frame": valid[0] if valid else None,
        "first_valid_s": round(valid[0] / fps, 2) if valid else None,
        "longest_valid_run": longest,
        "not_valid_because": named,
    }


def print_summary(sm: dict[str, Any]) -> None:
    t = Table(title="what each part found (no truth needed)")
    t.add_column("")
    t.add_column("frames", justify="right")
    t.add_row("hue found something", str(sm["found"]["hue"]))
    t.add_row("nn found something", str(sm["found"]["nn"]))
    apart = sm["apart_median_norm"]
    t.add_row(
        "both" + (f" (median {apart:.4f} apart, normalised)" if apart is not None else ""),
        str(sm["found_by_both"]),
    )
    first = sm["first_valid_frame"]
    t.add_row(
        "fused track valid"
        + (f" (first at frame {first}, {sm['first_valid_s']:g} s)" if first is not None else ""),
        str(sm["track_valid"]),
    )
    t.add_row("  its longest valid run", str(sm["longest_valid_run"]))
    for why, n in sm["not_valid_because"].items():
        t.add_row(f"  not valid: {why}", str(n))
    Console().print(t)


def entry(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="swarmdock replay",
        description="Perception + fusion on a recorded video, in lockstep, every frame (see the "
        "module doc for the truth CSV). Exit 0 on success, 2 on bad input.",
    )
    parser.add_argument("video", type=Path)
    parser.add_argument(
        "--mounting",
        type=m.Mounting,
        choices=list(m.Mounting),
        default=m.Mounting.CW90,
        help="how the camera is mounted (default cw90, the aPad's sideways camera)",
    )
    parser.add_argument("--truth", type=Path, help="per-frame truth CSV")
    parser.add_argument(
        "--imu",
        type=Path,
        help="the IMU's log beside the video (CSV: time_s, roll_rad, pitch_rad, yaw_rate_radps): "
        "the fusion undoes the wave pitch and roll and follows the aPad's turns with it, and "
        "the replay checks the log's signs against the detections' motion (a warning when "
        "one looks turned)",
    )
    parser.add_argument(
        "--config",
        type=Path,
        help="the aPad's vehicle file: its [services.fusion] section (camera calibration, "
        "filter) replaces the twin's defaults, and its [services.hue.params] the hue "
        "detector's (as calibrate-hue writes them)",
    )
    parser.add_argument("--model", type=Path, default=SHIPPED_MODEL, help="ONNX detector")
    parser.add_argument(
        "--verifier",
        type=Path,
        default=SHIPPED_VERIFIER,
        help="the nn's second look at its boxes (ONNX; default: the shipped one, as the service)",
    )
    parser.add_argument(
        "--no-verifier", action="store_true", help="the nn's detector alone, without its verifier"
    )
    parser.add_argument(
        "--persist-frames",
        type=int,
        default=PERSIST_FRAMES,
        metavar="N",
        help="a box the verifier doubted counts when it goes on a run of N frames (the first "
        "stage alone finding it at the same place) that the verifier accepted in one of its "
        f"frames (the nn service's persist_frames, default {PERSIST_FRAMES}; 0: each frame's "
        "own decision)",
    )
    parser.add_argument(
        "--condition", type=m.WaterCondition, choices=list(m.WaterCondition), default="calm"
    )
    parser.add_argument(
        "--rrd",
        type=Path,
        metavar="FILE",
        help="also write a rerun recording of the replay: the upright frames with both "
        "detectors' boxes, the fused track and the truth, and their offsets over time",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    why = persist_frames_problem(args.persist_frames)
    if why is not None:
        parser.error(f"--persist-frames {args.persist_frames}: {why}")
    if args.rrd is not None:
        make_dir(parser, args.rrd.parent, "--rrd")
    try:
        truth = read_truth(args.truth) if args.truth else None
        imu = read_imu(args.imu) if args.imu else None
        fusion = fusion_settings(args.config) if args.config else None
        hue_params = hue_params_of(args.config) if args.config else None
        recording = (
            ReplayRecording(args.rrd, mounting=args.mounting, truth=truth) if args.rrd else None
        )
        t0 = time.monotonic()
        try:
            frames, fps, counts = replay(
                args.video,
                mounting=args.mounting,
                model=args.model,
                verifier=None if args.no_verifier else args.verifier,
                condition=args.condition,
                progress=sys.stderr.isatty(),
                fusion=fusion,
                imu=imu,
                on_frame=recording.add if recording is not None else None,
                persist_frames=args.persist_frames,
                hue_params=hue_params,
            )
            fig = figures(frames, truth, fps, fusion=fusion) if truth is not None else None
            if recording is not None and fig is not None:
                recording.add_figures(fig)
        finally:
            if recording is not None:
                recording.close()
        wall_s = time.monotonic() - t0
    except ToolError as exc:
        if args.rrd is not None:
            args.rrd.unlink(missing_ok=True)  # no half a recording of a replay that failed
        print(f"swarmdock replay: {exc}", file=sys.stderr)
        return 2
    check = counts.pop("imu_check", None)
    doc: dict[str, Any] = {
        "video": str(args.video),
        "mounting": args.mounting.value,
        "fps": fps,
        "replay_frames_per_s": round(len(frames) / max(wall_s, 1e-9), 1),
        "fusion": counts,
        "summary": summary(frames, fps),
        "frames": frames,
    }
    if fig is not None:
        doc["figures"] = fig
    if check is not None:
        doc["imu_check"] = check
        if not check["verdict"].startswith(("ok", "too few")):
            print(f"swarmdock replay: warning: {check['verdict']}", file=sys.stderr)
    if recording is not None:
        doc["recording"] = str(args.rrd)
        print(
            f"wrote {args.rrd} ({recording.frames} frames; open it with `rerun {args.rrd}`)",
            file=sys.stderr,
        )
    if args.json:
        print(json.dumps(doc))
        return 0
    valid = sum(f["track_valid"] for f in frames)
    print(
        f"{args.video}: {len(frames)} frames at {fps:.1f} frames/s, replayed at "
        f"{doc['replay_frames_per_s']} frames/s; fused track valid in {valid}"
    )
    if check is not None:
        wander = ", ".join(f"{k} {v:.2f}" for k, v in check["wander_px"].items())
        print(
            f"IMU check ({check['detector']}, {check['pairs']} pairs of frames): "
            f"{check['verdict']}" + (f"; px a frame off: {wander}" if wander else "")
        )
    print_summary(doc["summary"])
    if "figures" in doc:
        print_figures(doc["figures"])
    return 0


FIGURE_COLUMNS = ("source", "RMSE ex", "RMSE ey", "found in view", "claimed, none in view")


def _num(x: float | None, fmt: str = ".4f") -> str:
    return "-" if x is None else format(x, fmt)


def figure_rows(fig: dict[str, Any]) -> list[tuple[str, ...]]:
    """The figures against the truth, a row per source (``FIGURE_COLUMNS``)."""
    return [
        (
            source,
            _num(fig[source]["rmse_ex"]),
            _num(fig[source]["rmse_ey"]),
            str(fig[source]["found_visible"]),
            str(fig[source]["claimed_while_empty"]),
        )
        for source in ("hue", "nn", "fused")
    ]


def figure_title(fig: dict[str, Any]) -> str:
    return (
        f"against the truth: {fig['visible_frames']} frames with the cap in view, "
        f"{fig['empty_frames']} without"
    )


def fused_lines(fig: dict[str, Any]) -> list[str]:
    """When the fused track acquired, and how it compares with the best detector."""
    fused = fig["fused"]
    acquire = f"acquired {_num(fused['acquire_s'], '.1f')} s after the cap came into view"
    if "acquire_within_5m_s" in fused:
        acquire += f", {_num(fused['acquire_within_5m_s'], '.1f')} s after it came within 5 m"
    lines = [acquire]
    best = fig["fused_vs_best"]
    if best["detector"] is not None:
        lines.append(
            f"fused RMSE ex {_num(best['fused_rmse_ex'])} against {best['detector']}'s "
            f"{_num(best['detector_rmse_ex'])} on the {best['frames']} frames both have: "
            f"{_num(best.get('ratio'), '.2f')}x"
        )
    return lines


def figures_markdown(fig: dict[str, Any]) -> str:
    """The same figures as ``print_figures``, as markdown (the recording's ``replay/figures``)."""
    head = "| " + " | ".join(FIGURE_COLUMNS) + " |"
    rule = "| " + " | ".join("---" for _ in FIGURE_COLUMNS) + " |"
    rows = ["| " + " | ".join(r) + " |" for r in figure_rows(fig)]
    return "\n".join([f"**{figure_title(fig)}**", "", head, rule, *rows, "", *fused_lines(fig)])


def print_figures(fig: dict[str, Any]) -> None:
    """The figures against the truth as a table, and the fused track against the best
    detector on the same frames."""
    t = Table(title=figure_title(fig))
    for col in FIGURE_COLUMNS:
        t.add_column(col, justify="right")
    for row in figure_rows(fig):
        t.add_row(*row)
    console = Console()
    console.print(t)
    for line in fused_lines(fig):
        console.print(line)
