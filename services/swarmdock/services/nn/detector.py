"""Run any single-class detector exported to ONNX, on the CPU, with onnxruntime.

Output layouts understood (detected from the model's outputs, never assumed):

* **Ultralytics YOLOv8 / YOLO11**: one output ``[1, 4 + classes, N]`` (or ``[1, N, 4 + classes]``)
  with (cx, cy, w, h) in input pixels and per-class scores; NMS runs here.
* **TensorFlow Object Detection API SSD**: ``detection_boxes`` ``[1, N, 4]`` (ymin, xmin, ymax,
  xmax, normalised), ``detection_scores`` ``[1, N]``, ``detection_classes`` ``[1, N]``,
  ``num_detections`` ``[1]`` (already suppressed).

Input size, layout (NCHW / NHWC), dtype (float32 / uint8) come from the model's input; the
colour order and scaling from its metadata (``channels``: rgb|bgr, ``scale``, ``mean``,
``std``), with the Ultralytics defaults (RGB, 1/255) for float models without metadata.

A **verifier** (:class:`BoxVerifier`, optional) takes a second look at each candidate box: a
small classifier on a patch of the frame at the camera's own resolution around the box (the
detector saw it shrunk to its input, a 10 px cap as ~4 px). A candidate's score becomes the
geometric mean of both; the verifier's metadata says how many candidates it looks at, from
which first-stage score, and the decision threshold on the combined score.
"""

from __future__ import annotations

import ast
import math
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import onnxruntime as ort
from numpy.typing import NDArray

from swarmdock.edge.horizon import ESTIMATE, GivenHorizon, given_or_estimated
from swarmdock.edge.mounting import upright
from swarmdock.schemas import imaging
from swarmdock.schemas.errors import SwarmdockError
from swarmdock.schemas.messages import Mounting

DEFAULT_SCORE_THRESHOLD = 0.35


class ModelError(SwarmdockError, ValueError):
    """A model file that cannot be loaded or whose layout is not understood (a service says it
    in one line and exits 2, as for any refused setting)."""


@dataclass(frozen=True)
class BoxDetection:
    box_raw_px: tuple[float, float, float, float]
    box_norm: tuple[float, float, float, float]
    ex_norm: float
    ey_norm: float
    score: float


@dataclass(frozen=True)
class Candidate(BoxDetection):
    """A first-stage box with its decision score (``score``: combined with the verifier's, when
    there is one) and the first stage's own (``stage1``)."""

    stage1: float

    def detection(self) -> BoxDetection:
        return BoxDetection(self.box_raw_px, self.box_norm, self.ex_norm, self.ey_norm, self.score)


def _cpu_session(path: Path, threads: int, what: str) -> ort.InferenceSession:
    """An onnxruntime CPU session on ``threads`` threads that never spin while idle."""
    if not path.is_file():
        raise ModelError(f"{what} file {path} does not exist")
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    try:
        return ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises its own untyped errors
        raise ModelError(f"cannot load {what} {path}: {exc}") from None


def verifier_patch(
    frame_bgr: NDArray[np.uint8],
    box_raw_px: tuple[float, float, float, float],
    mounting: Mounting,
    *,
    size_px: int,
    context: float,
) -> NDArray[np.uint8]:
    """What a verifier sees of a candidate: a square of ``context`` times the box's longer side
    (at least 16 px) centred on it, cut from the raw frame (edges replicated), turned
    world-upright, resized to ``size_px`` and in RGB. Training cuts its patches with this too."""
    x0, y0, x1, y1 = box_raw_px
    side = int(round(max(16.0, context * max(x1 - x0, y1 - y0))))
    # box edges are continuous coordinates, getRectSubPix's centre is in pixel centres
    centre = ((x0 + x1) / 2 - 0.5, (y0 + y1) / 2 - 0.5)
    patch = cv2.getRectSubPix(frame_bgr, (side, side), centre)
    patch = upright(patch, mounting)
    interp = cv2.INTER_AREA if side > size_px else cv2.INTER_LINEAR
    patch = cv2.resize(patch, (size_px, size_px), interpolation=interp)
    return np.asarray(cv2.cvtColor(patch, cv2.COLOR_BGR2RGB), np.uint8)


class BoxVerifier:
    """The second look (module docstring): an ONNX classifier from ``patches`` ``[N, 3, S, S]``
    (RGB in [0, 1]) to ``score`` ``[N]`` in [0, 1], with its patch geometry and thresholds in
    its metadata (``swarmdock.tools.train_verifier`` writes them)."""

    def __init__(self, model_path: Path | str, *, threads: int = 1) -> None:
        path = Path(model_path)
        self.session = _cpu_session(path, threads, "verifier")
        meta = self.session.get_modelmeta().custom_metadata_map
        try:
            self.patch_px = int(meta["patch_px"])
            self.context = float(meta["context"])
            #: first-stage boxes below this are dropped unseen
            self.candidate_threshold = float(meta["candidate_threshold"])
            self.max_candidates = int(meta["max_candidates"])
            #: the decision threshold on the combined score (chosen as its card says)
            self.score_threshold = float(meta["score_threshold"])
        except KeyError as exc:
            raise ModelError(f"{path}: verifier metadata has no {exc.args[0]}") from None
        except ValueError as exc:
            raise ModelError(f"{path}: verifier metadata: {exc}") from None
        self.path = path
        self.input_name = self.session.get_inputs()[0].name

    def scores(
        self,
        frame_bgr: NDArray[np.uint8],
        boxes_raw_px: list[tuple[float, float, float, float]],
        mounting: Mounting,
    ) -> NDArray[np.float32]:
        """The verifier's score of each box, in one batch."""
        if not boxes_raw_px:
            return np.zeros(0, np.float32)
        patches = np.stack(
            [
                verifier_patch(frame_bgr, b, mounting, size_px=self.patch_px, context=self.context)
                for b in boxes_raw_px
            ]
        )
        x = patches.transpose(0, 3, 1, 2).astype(np.float32) * np.float32(1.0 / 255.0)
        out = self.session.run(None, {self.input_name: x})[0]
        return np.asarray(out, np.float32).reshape(-1)


class OnnxDetector:
    def __init__(
        self,
        model_path: Path | str,
        *,
        threads: int = 1,
        score_threshold: float | None = None,
        nms_iou: float = 0.45,
        roi_drop_top: float = 0.25,
        roi_mode: str = "horizon",
        horizon_margin_top: float = 0.04,
        verifier: Path | str | None = None,
    ) -> None:
        path = Path(model_path)
        self.session = _cpu_session(path, threads, "model")
        self.path = path
        self.nms_iou = nms_iou
        meta = self.session.get_modelmeta().custom_metadata_map
        self.verifier = BoxVerifier(verifier, threads=threads) if verifier is not None else None
        #: boxes below this score are dropped: the caller's, else the verifier's own threshold
        #: on the combined score, else the model's own (their cards say how each was chosen),
        #: else 0.35
        own = (
            self.verifier.score_threshold
            if self.verifier is not None
            else float(meta.get("score_threshold", DEFAULT_SCORE_THRESHOLD))
        )
        #: the decision threshold the models' cards chose, whatever the caller cuts at
        self.own_threshold = own
        #: the threshold the detector's card chose for it alone (without the verifier)
        self.alone_threshold = float(meta.get("score_threshold", DEFAULT_SCORE_THRESHOLD))
        self.score_threshold = score_threshold if score_threshold is not None else own
        #: the first stage's own cut: with a verifier, its candidate threshold
        self.stage1_threshold = (
            self.verifier.candidate_threshold if self.verifier is not None else self.score_threshold
        )
        self.roi_drop_top = float(meta.get("roi_drop_top", roi_drop_top))
        if roi_mode not in ("horizon", "fixed"):
            raise ModelError(f"roi_mode={roi_mode!r}: horizon or fixed")
        #: "horizon": the ROI starts ``horizon_margin_top`` above the horizon found in the frame
        #: (all of the frame when none is found: the camera looks down at the water), never
        #: dropping more than the model saw in training; "fixed": always ``roi_drop_top``. Only
        #: a model trained on crops of varying height says so (metadata ``roi_drop_max``): any
        #: other runs fixed whatever was asked (``roi_mode`` is the mode in effect)
        self.roi_mode = roi_mode if "roi_drop_max" in meta else "fixed"
        self.horizon_margin_top = horizon_margin_top
        self.roi_drop_max = float(meta.get("roi_drop_max", self.roi_drop_top))
        #: "upright": the model was trained on world-upright crops, so each crop is turned
        #: upright first and any mounting works; "raw" (older models): the crop as mounted
        self.orientation = meta.get("orientation", "raw")
        if self.orientation not in ("raw", "upright"):
            raise ModelError(f"{path}: metadata orientation={self.orientation!r}: raw or upright")
        # the resize the model was trained with (bilinear unless its metadata says otherwise)
        self.interpolation = {"area": cv2.INTER_AREA, "nearest": cv2.INTER_NEAREST}.get(
            meta.get("interpolation", "linear"), cv2.INTER_LINEAR
        )
        inp = self.session.get_inputs()[0]
        self.input_name = inp.name
        shape = list(inp.shape)
        if len(shape) != 4:
            raise ModelError(f"{path}: input {inp.name} has shape {shape}, expected 4-D")
        self.nhwc = shape[3] in (1, 3) and shape[1] not in (1, 3)
        hw = shape[1:3] if self.nhwc else shape[2:4]
        if not all(isinstance(d, int) for d in hw):
            size = ast.literal_eval(meta.get("imgsz", "[320, 320]"))
            hw = [int(size[0]), int(size[1])]
        self.input_h, self.input_w = int(hw[0]), int(hw[1])
        self.uint8_input = "uint8" in inp.type
        self.rgb = meta.get("channels", "rgb").lower() == "rgb"
        default_scale = 1.0 if self.uint8_input else 1.0 / 255.0
        self.scale = float(meta.get("scale", default_scale))
        self.mean = np.array(ast.literal_eval(meta.get("mean", "[0, 0, 0]")), np.float32)
        self.std = np.array(ast.literal_eval(meta.get("std", "[1, 1, 1]")), np.float32)
        try:
            self.num_classes = max(1, len(ast.literal_eval(meta.get("names", "{0: 'amussel'}"))))
        except (ValueError, SyntaxError):
            self.num_classes = 1
        names = [o.name for o in self.session.get_outputs()]
        if {"detection_boxes", "detection_scores"} <= set(names):
            self.layout = "ssd"
        elif len(names) == 1:
            self.layout = "yolov8"
        else:
            raise ModelError(
                f"{path}: outputs {names} are neither a YOLOv8 export nor a TF OD "
                f"API SSD (detection_boxes / detection_scores / ...)"
            )
        self.output_names = names

    def preprocess(self, crop_bgr: NDArray[np.uint8]) -> NDArray[np.generic]:
        fast = (
            not self.uint8_input
            and not self.nhwc
            and self.interpolation == cv2.INTER_LINEAR
            and not self.mean.any()
            and bool(np.all(self.std == 1.0))
        )
        if fast:  # resize, colour swap, scale and NCHW in one OpenCV call
            return np.asarray(
                cv2.dnn.blobFromImage(
                    crop_bgr,
                    scalefactor=self.scale,
                    size=(self.input_w, self.input_h),
                    swapRB=self.rgb,
                    crop=False,
                )
            )
        img = cv2.resize(crop_bgr, (self.input_w, self.input_h), interpolation=self.interpolation)
        if self.rgb:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
        if self.uint8_input:
            tensor: NDArray[np.generic] = img
        else:
            f = img.astype(np.float32) * self.scale
            tensor = (f - self.mean) / self.std
        if not self.nhwc:
            tensor = np.transpose(tensor, (2, 0, 1))
        return np.ascontiguousarray(tensor[None])

    def run(self, tensor: NDArray[np.generic]) -> list[tuple[float, float, float, float, float]]:
        """Model input -> (x0, y0, x1, y1, score) in input pixels, after NMS."""
        outs = self.session.run(None, {self.input_name: tensor})
        if self.layout == "ssd":
            return self._decode_ssd(dict(zip(self.output_names, outs, strict=True)))
        return self._decode_yolo(outs[0])

    def _decode_yolo(
        self, out: NDArray[np.float32]
    ) -> list[tuple[float, float, float, float, float]]:
        a = np.asarray(out)[0]
        if a.ndim != 2:
            raise ModelError(f"YOLO output has shape {np.asarray(out).shape}")
        rows = 4 + self.num_classes
        if a.shape[0] != rows and (a.shape[1] == rows or a.shape[0] > a.shape[1]):
            a = a.T  # [N, 4 + classes]
        scores = a[4:].max(axis=0) if a.shape[0] > 5 else a[4]
        keep = scores >= self.stage1_threshold
        if not np.any(keep):
            return []
        cx, cy, w, h = a[0, keep], a[1, keep], a[2, keep], a[3, keep]
        s = scores[keep]
        boxes = np.stack([cx - w / 2, cy - h / 2, w, h], axis=1)
        idx = cv2.dnn.NMSBoxes(boxes.tolist(), s.tolist(), self.stage1_threshold, self.nms_iou)
        return [
            (
                float(boxes[i, 0]),
                float(boxes[i, 1]),
                float(boxes[i, 0] + boxes[i, 2]),
                float(boxes[i, 1] + boxes[i, 3]),
                float(s[i]),
            )
            for i in np.array(idx).reshape(-1)
        ]

    def _decode_ssd(
        self, outs: dict[str, NDArray[np.float32]]
    ) -> list[tuple[float, float, float, float, float]]:
        boxes = np.asarray(outs["detection_boxes"])[0]
        scores = np.asarray(outs["detection_scores"])[0]
        n = int(np.asarray(outs.get("num_detections", [len(scores)])).reshape(-1)[0])
        res = []
        for i in range(min(n, len(scores))):
            if scores[i] < self.stage1_threshold:
                continue
            y0, x0, y1, x1 = boxes[i]
            res.append(
                (
                    float(x0 * self.input_w),
                    float(y0 * self.input_h),
                    float(x1 * self.input_w),
                    float(y1 * self.input_h),
                    float(scores[i]),
                )
            )
        return res

    def roi_drop(
        self,
        frame_bgr: NDArray[np.uint8],
        mounting: Mounting,
        horizon: GivenHorizon = ESTIMATE,
    ) -> float:
        """The share of the upright frame's top left out of this frame's ROI (``horizon``: the
        frame's, when the camera found it already)."""
        if self.roi_mode == "fixed":
            return self.roi_drop_top
        found = given_or_estimated(horizon, frame_bgr, mounting)
        if found is None:
            return 0.0
        up_h = imaging.upright_size(frame_bgr.shape[1], frame_bgr.shape[0], mounting)[1]
        return min(self.roi_drop_max, max(0.0, found.top_px() / up_h - self.horizon_margin_top))

    def _crop(
        self,
        frame_bgr: NDArray[np.uint8],
        mounting: Mounting,
        horizon: GivenHorizon = ESTIMATE,
    ) -> tuple[NDArray[np.uint8], tuple[int, int, int, int], bool]:
        """The frame's ROI as the model sees it (turned upright when the model is), the ROI's
        raw pixels, and whether it was turned."""
        h, w = frame_bgr.shape[:2]
        roi = imaging.roi_raw_px(w, h, mounting, self.roi_drop(frame_bgr, mounting, horizon))
        crop = frame_bgr[roi[1] : roi[3], roi[0] : roi[2]]
        turned = self.orientation == "upright" and mounting != Mounting.UPRIGHT
        if turned:
            crop = np.asarray(upright(crop, mounting), np.uint8)
        return crop, roi, turned

    def model_input(self, frame_bgr: NDArray[np.uint8], mounting: Mounting) -> NDArray[np.generic]:
        """The tensor this detector feeds its model for a frame (what quantisation calibrates
        on)."""
        return self.preprocess(self._crop(frame_bgr, mounting)[0])

    def candidates(
        self,
        frame_bgr: NDArray[np.uint8],
        mounting: Mounting,
        horizon: GivenHorizon = ESTIMATE,
    ) -> list[Candidate]:
        """Every first-stage box the decision looks at (with a verifier, its ``max_candidates``
        best), with both scores, best combined score first; ``horizon``: the frame's horizon
        when the camera found it already (its header's), else the detector estimates it."""
        h, w = frame_bgr.shape[:2]
        crop, (x0, y0, x1, y1), turned = self._crop(frame_bgr, mounting, horizon)
        cw, ch = x1 - x0, y1 - y0
        sx, sy = crop.shape[1] / self.input_w, crop.shape[0] / self.input_h
        found = []
        for bx0, by0, bx1, by1, score in self.run(self.preprocess(crop)):
            scaled = (bx0 * sx, by0 * sy, bx1 * sx, by1 * sy)
            if turned:  # upright crop pixels back to the raw crop's
                scaled = imaging.upright_box_to_raw_px(scaled, cw, ch, mounting)
            box = (x0 + scaled[0], y0 + scaled[1], x0 + scaled[2], y0 + scaled[3])
            box = (max(0.0, box[0]), max(0.0, box[1]), min(float(w), box[2]), min(float(h), box[3]))
            found.append((box, score, score))
        if self.verifier is not None:
            found = sorted(found, key=lambda f: -f[1])[: self.verifier.max_candidates]
            second = self.verifier.scores(frame_bgr, [b for b, _, _ in found], mounting)
            found = [
                (b, s1, math.sqrt(s1 * float(s2)))
                for (b, s1, _), s2 in zip(found, second, strict=True)
            ]
        out = []
        for box, stage1, score in found:
            norm = imaging.raw_box_to_norm(box, w, h, mounting)
            out.append(
                Candidate(
                    box, norm, (norm[0] + norm[2]) / 2, (norm[1] + norm[3]) / 2, score, stage1
                )
            )
        return sorted(out, key=lambda c: -c.score)

    def detect_all(
        self,
        frame_bgr: NDArray[np.uint8],
        mounting: Mounting,
        horizon: GivenHorizon = ESTIMATE,
    ) -> list[BoxDetection]:
        """Every box in a frame at or above the decision threshold, best first (``horizon`` as
        for :meth:`candidates`)."""
        return [
            c.detection()
            for c in self.candidates(frame_bgr, mounting, horizon)
            if c.score >= self.score_threshold
        ]

    def detect(
        self,
        frame_bgr: NDArray[np.uint8],
        mounting: Mounting,
        horizon: GivenHorizon = ESTIMATE,
    ) -> BoxDetection | None:
        found = self.detect_all(frame_bgr, mounting, horizon)
        return found[0] if found else None


def _near(a: tuple[float, float, float, float], b: tuple[float, float, float, float]) -> bool:
    """Two normalised boxes at the same place: centres apart by at most the wider's width and
    the taller's height (and 0.05 either way, for tiny far caps)."""
    dx = abs((a[0] + a[2]) - (b[0] + b[2])) / 2
    dy = abs((a[1] + a[3]) - (b[1] + b[3])) / 2
    return dx <= max(a[2] - a[0], b[2] - b[0], 0.05) and dy <= max(a[3] - a[1], b[3] - b[1], 0.05)


class Persistence:
    """On a stream of frames, the candidates the verifier doubted that continue a run it vouched
    for.

    A verifier learns the caps its training renderers drew; a cap that looks otherwise (a white
    band over a dark body, in the harbour camera's video 8) can get a confident first stage and
    a doubting verifier in most frames, and then never a track. A *run* is the first stage
    finding a box (``stage1`` at or above the detector's own threshold, what it alone would
    have reported) at the same place (:func:`_near`) frame after frame; a run is *vouched for*
    once the verifier has accepted its box in one of its frames. A candidate under the decision
    threshold is kept when it continues a vouched run that has lasted ``frames`` frames (this
    one included). A run the verifier never accepted (a far buoy the first stage likes, in
    harbour video 13) stays dropped however long it lasts, and a single frame's doubt still
    drops a box; fusion's N-in-a-row rule comes on top. Pure: the caller says when the view
    changes (:meth:`reset`)."""

    def __init__(self, frames: int, *, alone_threshold: float, score_threshold: float) -> None:
        if frames < 2:
            raise ValueError(f"persist_frames={frames}: at least 2 (0 turns it off)")
        self.frames = frames
        self.alone_threshold = alone_threshold
        self.score_threshold = score_threshold
        #: the frames before: each strong box and whether its run is vouched for
        self._past: deque[list[tuple[tuple[float, float, float, float], bool]]] = deque(
            maxlen=frames - 1
        )

    def reset(self) -> None:
        """A new view (the pan moved, another dock, a gap in the stream): no run goes on."""
        self._past.clear()

    def step(self, candidates: list[Candidate]) -> list[Candidate]:
        """This frame's doubted candidates that continue a vouched run, best first; remembers
        the frame."""
        before = self._past[-1] if self._past else []
        full = len(self._past) == self._past.maxlen
        now, kept = [], []
        for c in candidates:
            if c.stage1 < self.alone_threshold:
                continue
            accepted = c.score >= self.score_threshold
            vouched = accepted or any(v and _near(c.box_norm, b) for b, v in before)
            now.append((c.box_norm, vouched))
            lasted = full and all(any(_near(c.box_norm, b) for b, _ in f) for f in self._past)
            if not accepted and vouched and lasted:
                kept.append(c)
        self._past.append(now)
        return sorted(kept, key=lambda c: -c.score)


class StreamDetector:
    """An :class:`OnnxDetector` on one camera's stream of frames: its detections, and when there
    are none, a doubted candidate that goes on a vouched run (:class:`Persistence`;
    ``persist_frames`` 0, or no verifier: the frame's own decision only, as on stills)."""

    #: a gap between frames after which nothing persists (a stalled camera, dropped frames)
    MAX_GAP_NS = 500_000_000

    def __init__(self, detector: OnnxDetector, persist_frames: int) -> None:
        self.detector = detector
        self.persistence = (
            Persistence(
                persist_frames,
                alone_threshold=detector.alone_threshold,
                score_threshold=detector.score_threshold,
            )
            if persist_frames and detector.verifier is not None
            else None
        )
        self._view: tuple[int, int] | None = None  # (dock, capture ns) of the frame before
        #: how many frames were answered by a persisted candidate
        self.persisted = 0

    def detect(
        self,
        frame_bgr: NDArray[np.uint8],
        mounting: Mounting,
        horizon: GivenHorizon = ESTIMATE,
        *,
        capture_ns: int,
        dock_index: int = 0,
        pan_moving: bool = False,
    ) -> BoxDetection | None:
        cands = self.detector.candidates(frame_bgr, mounting, horizon)
        best = next((c for c in cands if c.score >= self.detector.score_threshold), None)
        if self.persistence is None:
            return best.detection() if best is not None else None
        prev, self._view = self._view, (dock_index, capture_ns)
        if (
            pan_moving
            or prev is None
            or prev[0] != dock_index
            or not 0 < capture_ns - prev[1] <= self.MAX_GAP_NS
        ):
            self.persistence.reset()
        # the pan's own motion moves everything in the image: nothing of it is remembered
        kept = [] if pan_moving else self.persistence.step(cands)
        if best is not None:
            return best.detection()
        if kept:
            self.persisted += 1
            return kept[0].detection()
        return None
