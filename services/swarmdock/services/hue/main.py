"""``swarmdock hue``: hue-thresholding detections for every frame (latest-only in and out)."""

from __future__ import annotations

import time

from swarmdock.edge.horizon import of_header
from swarmdock.runtime.frames import detection_fields, frame_stream
from swarmdock.runtime.service import Runtime, ServiceSpec
from swarmdock.schemas import messages as m
from swarmdock.services.hue.config import HueSettings
from swarmdock.services.hue.detector import HueDetector


def main(settings: HueSettings, rt: Runtime) -> None:
    detector = HueDetector(settings.params)
    ir = settings.mode == "ir"
    source = m.DetectionSource.IR if ir else m.DetectionSource.HUE
    pub = rt.bus.publisher(rt.keys.detection(source.value), latest_only=True, local_first=True)
    found_frames = 0  # frames where it found a cap (the status': is it seeing anything?)
    for count, (header, image) in enumerate(
        frame_stream(rt, rt.keys.frame("ir" if ir else "rgb")), 1
    ):
        t0 = time.perf_counter()
        found = (
            detector.detect_ir(image, header.mounting)
            if ir
            else detector.detect(image, header.mounting, of_header(header))
        )
        pub.put(
            m.Detection(
                **rt.stamp(header.capture_ns),
                **detection_fields(source, header, found, time.perf_counter() - t0),
            )
        )
        found_frames += found is not None
        rt.detail.update(frames=count, found=found_frames)


SPEC = ServiceSpec(
    "hue",
    HueSettings,
    main,
    description="Hue-thresholding aMussel detector (or the legacy IR "
    "intensity mode with --set mode=ir).",
)


def entry(argv: list[str]) -> int:
    return SPEC.entry(argv)
