"""The network detector: both ONNX layouts (real models built here), the shipped model, and the
service's latest-frame-only behaviour over real Zenoh."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper
from pydantic import ValidationError

from swarmdock.runtime.frames import encode_jpeg
from swarmdock.schemas import messages as m
from swarmdock.services.nn.config import SHIPPED_MODEL, NnSettings
from swarmdock.services.nn.detector import (
    BoxVerifier,
    Candidate,
    ModelError,
    OnnxDetector,
    Persistence,
    StreamDetector,
    verifier_patch,
)
from swarmdock.services.nn.main import main as nn_main
from swarmdock.services.nn.params import SHIPPED_VERIFIER
from swarmdock.sim.render import Renderer

from .conftest import client_settings, frame_header, swarmdock_cli, wait_for
from .test_perception import scene


def _zero_from_input(name: str, nodes: list[Any], *, uint8: bool) -> str:
    """A scalar 0 that depends on the input (so the graph really reads it)."""
    src = name
    if uint8:
        nodes.append(helper.make_node("Cast", [name], ["as_float"], to=TensorProto.FLOAT))
        src = "as_float"
    nodes.append(helper.make_node("ReduceMean", [src], ["mean"], keepdims=0))
    nodes.append(helper.make_node("Mul", ["mean", "zero"], ["zero_dep"]))
    return "zero_dep"


def yolo_model(path: Path, preds: np.ndarray, size: int = 64) -> Path:
    nodes: list[Any] = []
    z = _zero_from_input("images", nodes, uint8=False)
    nodes.append(helper.make_node("Add", ["preds", z], ["output0"]))
    graph = helper.make_graph(
        nodes,
        "yolo",
        [helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, size, size])],
        [helper.make_tensor_value_info("output0", TensorProto.FLOAT, list(preds.shape))],
        initializer=[
            helper.make_tensor("preds", TensorProto.FLOAT, preds.shape, preds.ravel()),
            helper.make_tensor("zero", TensorProto.FLOAT, [], [0.0]),
        ],
    )
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)]), str(path))
    return path


def ssd_model(path: Path, boxes: np.ndarray, scores: np.ndarray, size: int = 64) -> Path:
    n = len(scores)
    nodes: list[Any] = []
    z = _zero_from_input("image_tensor", nodes, uint8=True)
    outs = {
        "detection_boxes": boxes.reshape(1, n, 4),
        "detection_scores": scores.reshape(1, n),
        "detection_classes": np.ones((1, n), np.float32),
        "num_detections": np.array([n], np.float32),
    }
    inits = [helper.make_tensor("zero", TensorProto.FLOAT, [], [0.0])]
    for name, arr in outs.items():
        inits.append(helper.make_tensor(f"c_{name}", TensorProto.FLOAT, arr.shape, arr.ravel()))
        nodes.append(helper.make_node("Add", [f"c_{name}", z], [name]))
    graph = helper.make_graph(
        nodes,
        "ssd",
        [helper.make_tensor_value_info("image_tensor", TensorProto.UINT8, [1, size, size, 3])],
        [
            helper.make_tensor_value_info(k, TensorProto.FLOAT, list(v.shape))
            for k, v in outs.items()
        ],
        initializer=inits,
    )
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)]), str(path))
    return path


FRAME = np.zeros((480, 640, 3), np.uint8)


def red_verifier(path: Path, **meta: object) -> Path:
    """A real verifier graph: a patch's score is the mean of its red channel."""
    nodes = [
        helper.make_node("Gather", ["patches", "red"], ["r"], axis=1),
        helper.make_node("ReduceMean", ["r"], ["score"], axes=[1, 2], keepdims=0),
    ]
    graph = helper.make_graph(
        nodes,
        "red",
        [helper.make_tensor_value_info("patches", TensorProto.FLOAT, ["n", 3, 8, 8])],
        [helper.make_tensor_value_info("score", TensorProto.FLOAT, ["n"])],
        initializer=[helper.make_tensor("red", TensorProto.INT64, [], [0])],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    for k, v in meta.items():
        prop = model.metadata_props.add()
        prop.key, prop.value = k, str(v)
    onnx.save(model, str(path))
    return path


VERIFIER_META = dict(
    patch_px=8, context=2.5, candidate_threshold=0.3, max_candidates=2, score_threshold=0.5
)


def test_yolov8_layout_is_decoded_with_nms(tmp_path: Path) -> None:
    # (cx, cy, w, h, score) columns: two overlapping boxes and one weak one
    preds = np.array(
        [[32, 33, 10], [32, 32, 50], [8, 8, 6], [8, 8, 6], [0.9, 0.85, 0.2]], np.float32
    )[None]
    det = OnnxDetector(yolo_model(tmp_path / "y.onnx", preds))
    assert det.layout == "yolov8" and (det.input_h, det.input_w) == (64, 64) and not det.nhwc
    found = det.detect_all(FRAME, m.Mounting.CW90)
    assert len(found) == 1  # NMS merged the pair, the threshold dropped the weak one
    d = found[0]
    assert d.score == pytest.approx(0.9)
    # input (32, 32) in the 480x480 ROI at raw x >= 160 -> raw (400, 240) -> upright centre column
    assert (d.ex_norm, d.ey_norm) == pytest.approx((0.0, -0.25), abs=1e-6)
    assert d.box_raw_px == pytest.approx((160 + 28 * 7.5, 28 * 7.5, 160 + 36 * 7.5, 36 * 7.5))


def test_yolo_transposed_output_is_understood(tmp_path: Path) -> None:
    preds = np.array([[16, 48, 8, 8, 0.7]], np.float32)[None]  # [1, N, 5]
    det = OnnxDetector(yolo_model(tmp_path / "t.onnx", preds))
    (d,) = det.detect_all(FRAME, m.Mounting.CW90)
    assert d.score == pytest.approx(0.7)


def test_ssd_layout_is_decoded(tmp_path: Path) -> None:
    boxes = np.array(
        [[0.25, 0.5, 0.75, 0.75], [0.0, 0.0, 0.1, 0.1]], np.float32
    )  # ymin xmin ymax xmax
    det = OnnxDetector(ssd_model(tmp_path / "s.onnx", boxes, np.array([0.8, 0.1], np.float32)))
    assert det.layout == "ssd" and det.nhwc and det.uint8_input
    (d,) = det.detect_all(FRAME, m.Mounting.CW90)
    assert d.score == pytest.approx(0.8)
    assert d.box_raw_px == pytest.approx(
        (160 + 0.5 * 480, 0.25 * 480, 160 + 0.75 * 480, 0.75 * 480)
    )


def test_bad_models_are_reported(tmp_path: Path) -> None:
    with pytest.raises(ModelError, match="does not exist"):
        OnnxDetector(tmp_path / "missing.onnx")
    (tmp_path / "junk.onnx").write_bytes(b"not a model")
    with pytest.raises(ModelError, match="cannot load"):
        OnnxDetector(tmp_path / "junk.onnx")


def test_the_service_refuses_a_bad_model_or_verifier_in_one_line(tmp_path: Path) -> None:
    """As any refused setting: exit 2 and the file named, not a traceback (exit 1)."""
    (tmp_path / "junk.onnx").write_bytes(b"not a model")
    for setting, said in (
        (f"verifier_path={tmp_path / 'missing.onnx'}", "verifier file"),
        (f"model_path={tmp_path / 'junk.onnx'}", "cannot load model"),
    ):
        out = swarmdock_cli("nn", "--set", setting)
        assert out.returncode == 2, out.stderr
        assert said in out.stderr and str(tmp_path) in out.stderr
        assert "Traceback" not in out.stderr


def test_the_verifier_rescores_the_first_stage_candidates(tmp_path: Path) -> None:
    # four well-apart boxes (cx, cy, w, h, score in input pixels: raw = 160 + 7.5 x, 7.5 y)
    preds = np.array(
        [[16, 48, 16, 48], [16, 48, 48, 16], [4, 4, 4, 4], [4, 4, 4, 4], [0.9, 0.8, 0.35, 0.25]],
        np.float32,
    )[None]
    frame = np.zeros((480, 640, 3), np.uint8)
    for cx, cy in ((16, 16), (16, 48), (48, 16)):  # red around all but the second box
        x, y = int(160 + 7.5 * cx), int(7.5 * cy)
        frame[y - 60 : y + 60, x - 60 : x + 60] = (0, 0, 255)
    frame[330:350, 540:560] = (0, 0, 255)  # beside the second box, inside its patch
    det = OnnxDetector(
        yolo_model(tmp_path / "y.onnx", preds),
        verifier=red_verifier(tmp_path / "v.onnx", **VERIFIER_META),
    )
    assert (det.score_threshold, det.stage1_threshold) == (0.5, 0.3)  # the verifier's own
    (d,) = det.detect_all(frame, m.Mounting.CW90)
    # the first box: all red, so the geometric mean of 0.9 and 1.0; the second's patch is
    # mostly black (dropped under 0.5); the third (0.35, red) is past max_candidates = 2; the
    # fourth (0.25) is under the candidate threshold
    assert d.score == pytest.approx(np.sqrt(0.9 * 1.0), abs=1e-6)
    assert d.box_raw_px == pytest.approx((160 + 14 * 7.5, 14 * 7.5, 160 + 18 * 7.5, 18 * 7.5))
    second = BoxVerifier(tmp_path / "v.onnx").scores(
        frame, [(160 + 46 * 7.5, 46 * 7.5, 160 + 50 * 7.5, 50 * 7.5)], m.Mounting.CW90
    )
    assert 0.0 < second[0] < 0.5  # the red square beside it shows in the patch, in part
    # a caller's threshold wins over the verifier's
    low = OnnxDetector(
        yolo_model(tmp_path / "y.onnx", preds),
        verifier=tmp_path / "v.onnx",
        score_threshold=0.05,
    )
    assert [round(x.score, 3) for x in low.detect_all(frame, m.Mounting.CW90)] == [
        pytest.approx(np.sqrt(0.9), abs=1e-3),
        pytest.approx(np.sqrt(0.8 * float(second[0])), abs=1e-3),
    ]


def test_a_verifier_without_its_metadata_is_refused(tmp_path: Path) -> None:
    meta = {k: v for k, v in VERIFIER_META.items() if k != "max_candidates"}
    with pytest.raises(ModelError, match="no max_candidates"):
        BoxVerifier(red_verifier(tmp_path / "v.onnx", **meta))
    with pytest.raises(ModelError, match=r"verifier file .* does not exist"):
        BoxVerifier(tmp_path / "none.onnx")


def test_a_patch_is_the_same_in_every_mounting() -> None:
    from swarmdock.edge.mounting import to_raw
    from swarmdock.schemas import imaging

    rng = np.random.default_rng(3)
    up = rng.integers(0, 255, (480, 640, 3), np.uint8)
    box_up = (300.0, 200.0, 340.0, 230.0)
    want = verifier_patch(up, box_up, m.Mounting.UPRIGHT, size_px=40, context=2.5)
    for mounting in (m.Mounting.CW90, m.Mounting.CCW90):
        raw = to_raw(up, mounting)
        rh, rw = raw.shape[:2]
        box = imaging.upright_box_to_raw_px(box_up, rw, rh, mounting)
        got = verifier_patch(raw, box, mounting, size_px=40, context=2.5)
        assert np.array_equal(got, want), mounting


def test_the_shipped_verifier_tells_caps_from_what_the_detector_mistakes() -> None:
    """On lake-camera frames of a seed nothing trained on: the verifier scores the detector's
    boxes on caps well above its boxes on anything else."""
    from swarmdock.tools.dataset import generate_lake
    from swarmdock.tools.evaluate import centre_hits

    first = OnnxDetector(SHIPPED_MODEL, score_threshold=0.1)
    second = BoxVerifier(SHIPPED_VERIFIER)
    on_caps: list[float] = []
    elsewhere: list[float] = []
    for raw, caps, _ in generate_lake(60, 990_099, progress=False):
        dets = first.detect_all(raw, m.Mounting.UPRIGHT)[: second.max_candidates]
        scores = second.scores(raw, [d.box_raw_px for d in dets], m.Mounting.UPRIGHT)
        for d, v in zip(dets, scores, strict=True):
            if any(centre_hits(d.box_raw_px, c) for c in caps):
                on_caps.append(float(v))
            elif not any(centre_hits(d.box_raw_px, c, margin=1.0) for c in caps):
                elsewhere.append(float(v))
    assert len(on_caps) >= 10 and len(elsewhere) >= 10
    assert np.median(on_caps) > 0.8 > 0.2 > np.median(elsewhere)


def test_shipped_model_finds_a_rendered_aMussel() -> None:
    det = OnnxDetector(SHIPPED_MODEL)
    assert det.layout == "yolov8"
    out = Renderer(seed=11).render(scene([(2.0, 0.3)]))
    (gt,) = out.truths
    d = det.detect(out.raw, m.Mounting.CW90)
    assert d is not None and d.score > 0.5
    x0, y0, x1, y1 = gt.box_norm
    assert x0 <= d.ex_norm <= x1 and y0 <= d.ey_norm <= y1
    assert det.detect(Renderer(seed=11).render(scene([])).raw, m.Mounting.CW90) is None
    both = OnnxDetector(SHIPPED_MODEL, verifier=SHIPPED_VERIFIER)
    d2 = both.detect(out.raw, m.Mounting.CW90)
    assert d2 is not None and d2.score >= both.score_threshold
    assert x0 <= d2.ex_norm <= x1 and y0 <= d2.ey_norm <= y1
    assert both.detect(Renderer(seed=11).render(scene([])).raw, m.Mounting.CW90) is None


def test_service_processes_only_the_latest_frame(
    router: str, make_bus: Any, run_service: Any
) -> None:
    svc = run_service("nn", client_settings(NnSettings, router), nn_main)
    rt = svc.rt
    bus = make_bus()
    dets = bus.subscribe(m.Detection, rt.keys.detection("nn"), latest_only=False)
    pub = bus.publisher(rt.keys.frame("rgb"), latest_only=True)
    jpeg = encode_jpeg(Renderer(seed=1).render(scene([(2.0, 0.0)])).raw)

    def header(seq: int) -> m.FrameHeader:
        return frame_header(capture_ns=1000 + seq, publish_ns=1000 + seq, seq=seq)

    got: list[m.Detection] = []
    assert wait_for(
        lambda: (
            (pub.put_frame(header(0), jpeg) or bool(got.extend(d.message for d in dets.take())))
            or bool(got)
        ),
        15,
    )
    got.clear()
    for seq in range(1, 41):  # a burst far faster than the model
        pub.put_frame(header(seq), jpeg)
    assert wait_for(
        lambda: (
            bool(got.extend(d.message for d in dets.take()))
            or (bool(got) and got[-1].frame_seq == 40)
        ),
        15,
    )
    seqs = [d.frame_seq for d in got]
    assert len(seqs) < 40 and seqs == sorted(seqs)  # stale frames dropped, never queued
    assert got[-1].capture_ns == 1040 and got[-1].detected  # stamped with its frame's capture time
    bad = m.FrameHeader(**{**header(41).model_dump(), "width_px": 10})
    pub.put_frame(bad, jpeg)  # header and image disagree: rejected, service keeps running
    assert wait_for(lambda: rt.bus.counters.rejected[rt.keys.frame("rgb")] >= 1, 10)
    assert svc.thread.is_alive()


def test_the_shipped_int8_detector_finds_what_the_float_one_finds() -> None:
    """The service runs the trained model quantised to int8 (twice as fast): on lake-camera
    frames of a seed nothing calibrated or trained on, it finds as many caps as the float model, its
    best box where the float model's is, at about its score."""
    from swarmdock.services.nn.params import TRAINED_MODEL
    from swarmdock.tools.dataset import generate_lake

    int8, fp32 = OnnxDetector(SHIPPED_MODEL), OnnxDetector(TRAINED_MODEL)
    quantised = onnx.load(str(SHIPPED_MODEL))
    assert any(n.op_type == "QuantizeLinear" for n in quantised.graph.node)
    assert "int8" in {p.key: p.value for p in quantised.metadata_props}["quantization"]
    assert int8.score_threshold == fp32.score_threshold  # the card's threshold, carried over
    from swarmdock.tools.evaluate import centre_hits

    found = {"int8": 0, "fp32": 0}
    apart: list[float] = []  # where both fire: how far apart their centres are
    for raw, caps, _ in generate_lake(40, 990_123, progress=False):
        both = {
            "int8": int8.detect(raw, m.Mounting.UPRIGHT),
            "fp32": fp32.detect(raw, m.Mounting.UPRIGHT),
        }
        for name, d in both.items():
            found[name] += d is not None and any(centre_hits(d.box_raw_px, c) for c in caps)
        a, b = both["int8"], both["fp32"]
        if a is not None and b is not None:
            apart.append(math.hypot(a.ex_norm - b.ex_norm, a.ey_norm - b.ey_norm))
            assert abs(a.score - b.score) < 0.1
    assert found["fp32"] >= 15 and abs(found["int8"] - found["fp32"]) <= 2, found
    assert len(apart) >= 15 and float(np.median(apart)) < 0.005 and max(apart) < 0.03, apart


def test_quantize_writes_an_int8_model_the_detector_runs(tmp_path: Path) -> None:
    """``python -m swarmdock.tools.quantize`` on a few calibration frames: an int8 model with
    the trained model's metadata and a note of how it was made; a missing model is refused."""
    from swarmdock.services.nn.params import TRAINED_MODEL
    from swarmdock.tools.quantize import quantize

    out = tmp_path / "det_int8.onnx"
    assert quantize(TRAINED_MODEL, out, lake=2, twin=2, progress=False) == 4
    meta = {p.key: p.value for p in onnx.load(str(out)).metadata_props}
    trained = {p.key: p.value for p in onnx.load(str(TRAINED_MODEL)).metadata_props}
    assert {k: meta[k] for k in trained} == trained
    assert "x2" in meta["quantization"] and TRAINED_MODEL.name in meta["quantization"]
    det = OnnxDetector(out)
    assert det.layout == "yolov8" and det.roi_mode == OnnxDetector(TRAINED_MODEL).roi_mode

    def tool(*argv: str) -> subprocess.CompletedProcess[str]:
        cmd = [sys.executable, "-m", "swarmdock.tools.quantize", *argv]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=120)

    bad = tool("--model", str(tmp_path / "none.onnx"), "--out", str(tmp_path / "x.onnx"))
    assert bad.returncode == 2 and "does not exist" in bad.stderr, bad.stderr
    none = tool("--lake-frames", "0", "--twin-frames", "0", "--out", str(tmp_path / "x.onnx"))
    assert none.returncode == 2 and "at least one frame" in none.stderr, none.stderr
    assert not (tmp_path / "x.onnx").exists()


def _cand(x: float, score: float, stage1: float, w: float = 0.04) -> Candidate:
    box = (x - w / 2, -0.02, x + w / 2, 0.02)
    return Candidate((0.0, 0.0, 1.0, 1.0), box, x, 0.0, score, stage1)


def test_persistence_keeps_a_doubted_candidate_that_goes_on_a_run_the_verifier_vouched_for() -> (
    None
):
    keep = Persistence(3, alone_threshold=0.5, score_threshold=0.6)
    doubted, accepted = _cand(0.2, score=0.4, stage1=0.7), _cand(0.2, score=0.8, stage1=0.9)
    # a run the verifier never accepted (a far buoy the first stage likes): never kept
    assert [keep.step([doubted]) for _ in range(5)] == [[]] * 5
    # once it accepts the run's box, the doubted frames after it go on the run
    assert keep.step([accepted]) == []  # the frame's own decision, never "kept"
    assert keep.step([doubted]) == [doubted] and keep.step([doubted]) == [doubted]
    # a box that drifts by less than its width is the same run; one far off is not
    assert keep.step([_cand(0.23, 0.4, 0.7)]) != []
    assert keep.step([_cand(0.6, 0.4, 0.7)]) == []
    # the run broke there: the vouching is gone with it
    assert [keep.step([doubted]) for _ in range(4)] == [[]] * 4
    # a run must last the frames asked for, vouched or not
    keep.reset()
    assert keep.step([accepted]) == [] and keep.step([doubted]) == []
    assert keep.step([doubted]) == [doubted]
    # a first stage too weak to have reported it alone breaks the run
    keep.reset()
    weak = _cand(0.2, score=0.4, stage1=0.45)
    steps = ([accepted], [doubted], [weak], [doubted], [doubted], [doubted])
    assert [keep.step(c) for c in steps] == [[]] * 6
    with pytest.raises(ValueError, match="at least 2"):
        Persistence(1, alone_threshold=0.5, score_threshold=0.6)


def test_stream_detector_keeps_a_doubted_rendered_cap_and_forgets_on_a_new_view() -> None:
    # real frames through the real models: the same cap at 2.2 m (combined score ~0.94) and at
    # 2.0 m (~0.83) seen by a verifier whose threshold (0.9) accepts the one and doubts the other
    thr = 0.9
    det = OnnxDetector(SHIPPED_MODEL, verifier=SHIPPED_VERIFIER, score_threshold=thr)
    hi = Renderer(seed=11).render(scene([(2.2, 0.3)])).raw
    lo = Renderer(seed=11).render(scene([(2.0, 0.3)])).raw
    empty = Renderer(seed=11).render(scene([])).raw
    (c,) = [c for c in det.candidates(lo, m.Mounting.CW90) if c.stage1 >= det.alone_threshold]
    assert c.score < thr and det.detect(lo, m.Mounting.CW90) is None
    assert det.detect(hi, m.Mounting.CW90) is not None
    stream = StreamDetector(det, 3)
    t = iter(range(0, 100_000_000_000, 100_000_000))

    def run(*frames: Any, **view: Any) -> list[bool]:
        return [
            stream.detect(f, m.Mounting.CW90, capture_ns=next(t), **view) is not None
            for f in frames
        ]

    assert run(lo, lo, lo, lo) == [False] * 4  # never vouched for
    assert run(hi, lo, lo) == [True, True, True]
    found = stream.detect(lo, m.Mounting.CW90, capture_ns=next(t))
    assert found is not None and (found.ex_norm, found.score) == (c.ex_norm, c.score)
    assert stream.persisted == 3
    assert run(empty, lo, lo, lo) == [False] * 4  # an empty frame ends the run
    assert run(hi, lo, lo, pan_moving=True) == [True, False, False]  # the pan moves
    assert run(lo, lo, lo) == [False] * 3  # a new view: nothing vouched for
    assert run(hi, lo) == [True, True]  # the run of three goes on, now vouched for
    assert run(lo, pan_moving=True) == [False]
    assert run(hi, lo, lo) == [True, False, True]  # a run must last 3 frames of the new view
    assert run(lo, dock_index=2) == [False]  # another dock's view
    assert run(hi, lo, lo, dock_index=2) == [True, True, True]
    next(t), next(t), next(t), next(t), next(t), next(t)  # a stalled camera: 0.7 s without frames
    assert run(lo, lo, lo, dock_index=2) == [False] * 3
    off = StreamDetector(det, 0)
    assert off.persistence is None
    assert [
        off.detect(f, m.Mounting.CW90, capture_ns=i) is not None
        for i, f in enumerate((hi, lo, lo, lo), 1)
    ] == [True, False, False, False]
    # with the shipped thresholds the frame's own decision answers, as detect does
    shipped = StreamDetector(OnnxDetector(SHIPPED_MODEL, verifier=SHIPPED_VERIFIER), 3)
    own = OnnxDetector(SHIPPED_MODEL, verifier=SHIPPED_VERIFIER).detect(lo, m.Mounting.CW90)
    assert shipped.detect(lo, m.Mounting.CW90, capture_ns=1) == own and shipped.persisted == 0


def test_persist_frames_is_off_or_a_run_of_at_least_two() -> None:
    assert NnSettings().persist_frames == 3 and NnSettings(persist_frames=0).persist_frames == 0
    for bad in (1, -1, 31):
        with pytest.raises(ValidationError, match="0 \\(off\\) or 2 to 30"):
            NnSettings(persist_frames=bad)
    assert NnSettings(persist_frames=30).persist_frames == 30


def test_the_service_publishes_a_doubted_cap_that_goes_on_a_vouched_run(
    router: str, make_bus: Any, run_service: Any
) -> None:
    """Over real Zenoh, frame by frame, the default persist_frames: the same cap at 2.2 m and
    at 2.0 m, with a decision threshold (0.9) that accepts the one and doubts the other (as
    JPEG too: checked first); the header's capture time, pan and dock decide what goes on."""
    thr = 0.9
    hi, lo = (encode_jpeg(Renderer(seed=11).render(scene([(d, 0.3)])).raw) for d in (2.2, 2.0))
    det = OnnxDetector(SHIPPED_MODEL, verifier=SHIPPED_VERIFIER, score_threshold=thr)
    for jpeg, accepted in ((hi, True), (lo, False)):
        image = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
        (c,) = [c for c in det.candidates(image, m.Mounting.CW90) if c.stage1 >= 0.5]
        assert (c.score >= thr) is accepted
    settings = client_settings(NnSettings, router, score_threshold=thr)
    svc = run_service("nn", settings, nn_main)
    rt = svc.rt
    bus = make_bus()
    dets = bus.subscribe(m.Detection, rt.keys.detection("nn"), latest_only=False)
    pub = bus.publisher(rt.keys.frame("rgb"), latest_only=True)
    # until the service listens: one frame again and again (another dock's: it is forgotten)
    warm = frame_header(capture_ns=1, seq=0, dock_index=3)
    assert wait_for(lambda: pub.put_frame(warm, hi) or bool(dets.take()), 15, step_s=0.3)
    seq = iter(range(1, 1000))

    def detected(jpeg: bytes, **view: Any) -> bool:
        """One frame 100 ms after the one before, and the service's answer for it."""
        n = next(seq)
        header = frame_header(capture_ns=n * 100_000_000, seq=n, **view)
        frames = rt.detail.get("frames", 0)
        # a latest-only publisher may drop a put on a loaded machine: again until it is taken
        assert wait_for(
            lambda: rt.detail.get("frames", 0) > frames or pub.put_frame(header, jpeg) or False,
            15,
            step_s=1.0,
        )
        got: list[m.Detection] = []

        def answered() -> bool:
            got.extend(d.message for d in dets.take() if d.message.frame_seq == n)
            return bool(got)

        assert wait_for(answered, 15), n
        return got[0].detected

    assert [detected(f) for f in (lo, lo, lo, hi, lo)] == [False, False, False, True, True]
    assert detected(lo, pan_moving=True) is False
    assert [detected(f) for f in (lo, lo, hi, lo)] == [False, False, True, True]
    assert [detected(f, dock_index=1) for f in (lo, hi, lo)] == [False, True, True]
    assert rt.detail["persisted"] == 3
