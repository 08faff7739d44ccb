"""``swarmdock nn``: neural-network detections, always on the newest frame only (a slow model
never builds a queue); each detection carries the capture time of its frame."""

from __future__ import annotations

import time

from swarmdock.edge.horizon import of_header
from swarmdock.runtime.frames import detection_fields, frame_stream
from swarmdock.runtime.service import Runtime, ServiceSpec
from swarmdock.schemas import messages as m
from swarmdock.services.nn.config import NnSettings
from swarmdock.services.nn.detector import OnnxDetector


def main(settings: NnSettings, rt: Runtime) -> None:
    detector = OnnxDetector(
        settings.model_path,
        threads=settings.threads,
        score_threshold=settings.score_threshold,
        nms_iou=settings.nms_iou,
        roi_drop_top=settings.roi_drop_top,
        roi_mode=settings.roi_mode,
        horizon_margin_top=settings.horizon_margin_top,
        verifier=settings.verifier_path if settings.verify else None,
    )
    rt.log.info(
        "model loaded",
        extra={
            "fields": {
                "model": str(settings.model_path),
                "layout": detector.layout,
                "input": [detector.input_h, detector.input_w],
                "roi_mode": detector.roi_mode,  # fixed for a model not trained on varying crops
                "verifier": str(settings.verifier_path) if settings.verify else None,
                "score_threshold": detector.score_threshold,
            }
        },
    )
    pub = rt.bus.publisher(rt.keys.detection("nn"), latest_only=True, local_first=True)
    for count, (header, image) in enumerate(frame_stream(rt, rt.keys.frame("rgb")), 1):
        t0 = time.perf_counter()
        found = detector.detect(image, header.mounting, of_header(header))
        pub.put(
            m.Detection(
                **rt.stamp(header.capture_ns),
                **detection_fields(m.DetectionSource.NN, header, found, time.perf_counter() - t0),
            )
        )
        rt.detail["frames"] = count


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
