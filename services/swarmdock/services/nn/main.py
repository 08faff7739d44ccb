"""``swarmdock nn``: neural-network detections, always on the newest frame only (a slow model
never builds a queue); each detection carries the capture time of its frame."""

from __future__ import annotations

import time

from swarmdock.edge.horizon import of_header
from swarmdock.runtime.frames import detection_fields, frame_stream
from swarmdock.runtime.service import Runtime, ServiceSpec
from swarmdock.schemas import messages as m
from swarmdock.services.nn.config import NnSettings
from swarmdock.services.nn.detector import OnnxDetector, StreamDetector


def main(settings: NnSettings, rt: Runtime) -> None:
    onnx = OnnxDetector(
        settings.model_path,
        threads=settings.threads,
        score_threshold=settings.score_threshold,
        nms_iou=settings.nms_iou,
        roi_drop_top=settings.roi_drop_top,
        roi_mode=settings.roi_mode,
        horizon_margin_top=settings.horizon_margin_top,
        verifier=settings.verifier_path if settings.verify else None,
    )
    detector = StreamDetector(onnx, settings.persist_frames)
    rt.log.info(
        "model loaded",
        extra={
            "fields": {
                "model": str(settings.model_path),
                "layout": onnx.layout,
                "input": [onnx.input_h, onnx.input_w],
                "roi_mode": onnx.roi_mode,  # fixed for a model not trained on varying crops
                "verifier": str(settings.verifier_path) if settings.verify else None,
                "score_threshold": onnx.score_threshold,
                "persist_frames": settings.persist_frames if detector.persistence else 0,
            }
        },
    )
    pub = rt.bus.publisher(rt.keys.detection("nn"), latest_only=True, local_first=True)
    found_frames = 0  # frames where it found a cap (the status': is it seeing anything?)
    for count, (header, image) in enumerate(frame_stream(rt, rt.keys.frame("rgb")), 1):
        t0 = time.perf_counter()
        found = detector.detect(
            image,
            header.mounting,
            of_header(header),
            capture_ns=header.capture_ns,
            dock_index=header.dock_index,
            pan_moving=header.pan_moving,
        )
        pub.put(
            m.Detection(
                **rt.stamp(header.capture_ns),
                **detection_fields(m.DetectionSource.NN, header, found, time.perf_counter() - t0),
            )
        )
        found_frames += found is not None
        rt.detail.update(frames=count, found=found_frames, persisted=detector.persisted)


SPEC = ServiceSpec(
    "nn",
    NnSettings,
    main,
    description="Neural-network aMussel detector: any single-class ONNX "
    "detector (YOLOv8/YOLO11 or TF OD API SSD layout) on the CPU, each candidate box "
    "looked at again by a verifier on a full-resolution patch (verify=false: the detector "
    "alone); ships both trained models.",
)


def entry(argv: list[str]) -> int:
    return SPEC.entry(argv)
