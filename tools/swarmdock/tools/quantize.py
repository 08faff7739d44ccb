"""Quantise the trained detector to int8 for the vehicle (the ``eval`` extra: onnx).

    python -m swarmdock.tools.quantize          # amussel_det.onnx -> amussel_det_int8.onnx

onnxruntime's static quantisation (QDQ, activations uint8, weights int8 per channel, the
format the field notes in SPEC.md found fastest here) of the convolutions only, calibrated on
frames rendered afresh by both training renderers (never an evaluation set), each passed
through the detector's own preprocessing (its horizon ROI, crop, resize) so the activation
ranges are the service's. The first convolution (the raw image) and the head's last (box and
objectness) stay in float, as does the decoding after it: quantising those cost 0.05-0.12 of
mAP@0.5 on the in-domain sets, the rest nothing measurable (the model card). The trained
model's metadata (layout, ROI, threshold) is copied, and ``quantization`` says how it was made.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from rich.progress import Progress

from swarmdock.runtime.frames import jpeg_round_trip
from swarmdock.schemas import messages as m
from swarmdock.services.nn.detector import ModelError, OnnxDetector
from swarmdock.services.nn.params import SHIPPED_MODEL, TRAINED_MODEL
from swarmdock.tools.dataset import generate, generate_lake

#: kept in float (module doc): the convolution on the image and the head's last
FLOAT_NODES = ("/net/s1/s1.0/Conv", "/net/head/head.1/Conv")
#: the shipped model's calibration: lake camera and camera twin frames, seeds of their own
LAKE_FRAMES, LAKE_SEED = 150, 929292
TWIN_FRAMES, TWIN_SEED = 100, 939393
PERCENTILE = 99.999


def calibration_frames(
    lake: int, twin: int, *, progress: bool
) -> Iterator[tuple[NDArray[np.uint8], m.Mounting]]:
    """Fresh frames of both renderers, through a JPEG round trip at each frame's own quality
    (as ``swarmdock dataset`` writes them and a JPEG camera sends them)."""

    for frame, _boxes, quality in generate_lake(lake, LAKE_SEED, progress=progress):
        yield jpeg_round_trip(frame, quality), m.Mounting.UPRIGHT
    for frame, _boxes, quality in generate(twin, TWIN_SEED, progress=progress):
        yield jpeg_round_trip(frame, quality), m.Mounting.CW90


def model_inputs(
    det: OnnxDetector, frames: Iterator[tuple[NDArray[np.uint8], m.Mounting]]
) -> list[NDArray[np.generic]]:
    """The tensors ``det`` feeds its model for these frames (its own preprocessing)."""
    return [det.model_input(frame, mounting) for frame, mounting in frames]


def quantize(
    model: Path,
    out: Path,
    *,
    lake: int = LAKE_FRAMES,
    twin: int = TWIN_FRAMES,
    progress: bool = True,
) -> int:
    """Write the int8 model to ``out``; return how many calibration tensors it saw."""
    import onnx
    from onnxruntime.quantization import (
        CalibrationDataReader,
        CalibrationMethod,
        QuantFormat,
        QuantType,
        quantize_static,
    )
    from onnxruntime.quantization.shape_inference import quant_pre_process

    det = OnnxDetector(model, verifier=None)
    tensors = model_inputs(det, calibration_frames(lake, twin, progress=progress))
    name = det.input_name

    class Reader(CalibrationDataReader):  # type: ignore[misc]
        def __init__(self) -> None:
            self._it = iter(tensors)

        def get_next(self) -> dict[str, NDArray[np.generic]] | None:
            t = next(self._it, None)
            return None if t is None else {name: t}

    with tempfile.TemporaryDirectory() as tmp:
        pre = Path(tmp) / "pre.onnx"
        # (symbolic shape inference would need sympy; this model's shapes are all static)
        quant_pre_process(str(model), str(pre), skip_symbolic_shape=True)
        with Progress(disable=not progress, transient=True) as bar:
            bar.add_task("calibrating and quantising", total=None)
            quantize_static(
                str(pre),
                str(out),
                Reader(),
                quant_format=QuantFormat.QDQ,
                activation_type=QuantType.QUInt8,
                weight_type=QuantType.QInt8,
                per_channel=True,
                calibrate_method=CalibrationMethod.Percentile,
                op_types_to_quantize=["Conv"],
                nodes_to_exclude=list(FLOAT_NODES),
                extra_options={"CalibPercentile": PERCENTILE},
            )
    src, q = onnx.load(str(model)), onnx.load(str(out))
    del q.metadata_props[:]
    for p in src.metadata_props:
        if p.key != "quantization":
            q.metadata_props.add(key=p.key, value=p.value)
    q.metadata_props.add(
        key="quantization",
        value=f"int8 QDQ (uint8 activations, int8 per-channel weights), Conv only, "
        f"{', '.join(FLOAT_NODES)} in float; percentile {PERCENTILE} over {len(tensors)} "
        f"frames (lake camera seed {LAKE_SEED} x{lake}, camera twin seed {TWIN_SEED} x{twin}); "
        f"from {model.name}",
    )
    onnx.save(q, str(out))
    return len(tensors)


def entry(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m swarmdock.tools.quantize",
        description="Quantise the trained detector to int8 for the vehicle (module doc). "
        "Exit 0 on success, 2 on a model it cannot read.",
    )
    ap.add_argument("--model", type=Path, default=TRAINED_MODEL, help="the float ONNX detector")
    ap.add_argument("--out", type=Path, default=SHIPPED_MODEL, help="the int8 model to write")
    ap.add_argument("--lake-frames", type=int, default=LAKE_FRAMES)
    ap.add_argument("--twin-frames", type=int, default=TWIN_FRAMES)
    args = ap.parse_args(argv)
    if args.lake_frames < 0 or args.twin_frames < 0 or args.lake_frames + args.twin_frames < 1:
        ap.error("calibration needs at least one frame")
    try:
        n = quantize(
            args.model,
            args.out,
            lake=args.lake_frames,
            twin=args.twin_frames,
            progress=sys.stderr.isatty(),
        )
    except ModelError as exc:
        print(f"quantize: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {args.out} (calibrated on {n} frames)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(entry(sys.argv[1:]))
