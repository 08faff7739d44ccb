"""``swarmdock align``: the pan fine-alignment as a perception output. Finds the dock's housing in
frames taken with the pan at rest and publishes the correction; docking never touches pixels."""

from __future__ import annotations

import cv2
import numpy as np

from swarmdock.runtime.errors import SettingsError
from swarmdock.runtime.frames import decode_image
from swarmdock.runtime.service import Runtime, ServiceSpec
from swarmdock.schemas import messages as m
from swarmdock.schemas.errors import DecodeError
from swarmdock.services.align.alignment import DockAligner
from swarmdock.services.align.config import AlignSettings
from swarmdock.services.align.gate import MeasureGate


def load_aligner(settings: AlignSettings) -> DockAligner:
    template = cv2.imread(str(settings.template_path), cv2.IMREAD_COLOR)
    if template is None:
        raise SettingsError(f"template_path {settings.template_path}: not a readable image")
    try:
        return DockAligner(
            np.asarray(template, np.uint8),
            focal_px=settings.focal_px,
            strip_fraction=settings.strip_fraction,
            min_matches=settings.min_matches,
        )
    except ValueError as exc:
        raise SettingsError(f"template_path {settings.template_path}: {exc}") from None


def main(settings: AlignSettings, rt: Runtime) -> None:
    aligner = load_aligner(settings)
    gate = MeasureGate(rate_hz=settings.rate_hz, window_s=settings.window_s)
    frame_in = rt.bus.subscribe(m.FrameHeader, rt.keys.frame("rgb"), latest_only=True, frames=True)
    pan_in = rt.bus.subscribe(m.PanState, rt.keys.pan_state(), latest_only=False, wakes=False)
    docking_in = rt.bus.subscribe(
        m.DockingState, rt.keys.docking_state(), latest_only=True, wakes=False
    )
    pub = rt.bus.publisher(rt.keys.pan_alignment(), latest_only=True)
    measured = 0
    while not rt.stop.is_set():
        rt.bus.wait(0.05)
        got_state = docking_in.latest()
        if got_state is not None and settings.follow_docking:
            gate.docking(got_state.message.aligning)
            rt.detail["docking_aligning"] = got_state.message.aligning
        for p in pan_in.take():
            s = p.message
            gate.pan(
                s.capture_ns,
                dock_index=s.dock_index,
                target_rad=s.target_angle_rad,
                moving=s.moving,
                commands=s.commands,
            )
        got = frame_in.latest()
        if got is None:
            continue
        h = got.message
        if not gate.admit(h.capture_ns, pan_moving=h.pan_moving, dock_index=h.dock_index):
            continue
        try:
            image = decode_image(h, got.payload)
        except DecodeError as exc:
            rt.log.warning("rejected frame", extra={"fields": {"reason": str(exc)}})
            continue
        found = aligner.measure(image, h.mounting)
        measured += 1
        pub.put(
            m.PanAlignment(
                **rt.stamp(h.capture_ns),
                dock_index=h.dock_index,
                found=found is not None,
                offset_px=found.offset_px if found else 0.0,
                offset_rad=found.offset_rad if found else 0.0,
                matches=found.matches if found else 0,
            )
        )
        rt.detail.update(measured=measured, offset_px=round(found.offset_px, 1) if found else None)


SPEC = ServiceSpec(
    "align",
    AlignSettings,
    main,
    description="Pan fine-alignment: finds the dock housing (SIFT + FLANN against a template "
    "image) in frames taken with the pan at rest, while the docking service aligns the pan "
    "(its state's 'aligning'; follow_docking=false: whenever the pan settled), and publishes "
    "the correction.",
)


def entry(argv: list[str]) -> int:
    return SPEC.entry(argv)
