"""Parameters of the hue core: plain pydantic, no Zenoh, no service settings."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator


class HueParams(BaseModel):
    """Every threshold of the hue detector (OpenCV HSV: hue 0..180, S and V 0..255)."""

    model_config = ConfigDict(extra="forbid")
    #: "horizon": the ROI starts just above the horizon estimated in each frame (and the
    #: geometry checks measure rows from it); "fixed": drop ``roi_drop_top`` of the upright image
    roi_mode: Literal["horizon", "fixed"] = "horizon"
    roi_drop_top: float = Field(default=0.25, ge=0.0, lt=1.0)
    #: horizon mode: share of the upright height kept above the horizon line (wave pitch,
    #: a cap's top standing over a far horizon)
    horizon_margin_top: float = Field(default=0.04, ge=0.0, lt=1.0)
    #: horizon mode, no horizon found (the camera looks down at water, fog): drop this share
    roi_fallback_drop_top: float = Field(default=0.0, ge=0.0, lt=1.0)
    clahe_clip: float = Field(default=2.0, gt=0.0)
    clahe_tiles: int = Field(default=8, ge=1, le=64)
    hue_low_max: int = Field(default=8, ge=0, le=180)  # red: hue <= this ...
    hue_high_min: int = Field(default=168, ge=0, le=180)  # ... or hue >= this (wrap at 0/180)
    sat_min: int = Field(default=120, ge=0, le=255)
    val_min: int = Field(default=70, ge=0, le=255)
    min_area_px: int = Field(default=5, ge=1)
    #: a blob larger than this whose centre is above ``high_ey`` cannot be an aMussel
    max_area_high_px: int = Field(default=900, ge=1)
    high_ey: float = Field(default=0.0, ge=-1.0, le=1.0)
    #: upright height / width of a cap seen from the mast is never flatter than this
    min_aspect: float = Field(default=0.28, ge=0.0)
    max_aspect: float = Field(default=2.5, gt=0.0)
    #: perspective checks: a cap at a given image row has a predictable width and stands out of
    #: the water (taller than flat debris at that row). "horizon": from rows below the horizon
    #: found in the frame, over a range of mast heights and lenses (no calibration);
    #: "calibrated": from ``camera_tilt_rad``, ``focal_px`` and ``cap_above_camera_m``
    geometry_checks: bool = True
    geometry: Literal["horizon", "calibrated"] = "calibrated"
    #: calibrated geometry: take the tilt from the horizon when one is found in the frame
    tilt_from_horizon: bool = True
    #: horizon geometry: the range of lens heights over the water a real mount has
    mast_min_m: float = Field(default=0.25, gt=0.0)
    mast_max_m: float = Field(default=1.5, gt=0.0)
    #: horizon geometry: the longest focal length expected, as a share of the upright width
    #: (1.2 = a 45 deg horizontal field of view); flat debris seen through it is the flattest
    focal_max_widths: float = Field(default=1.2, gt=0.0)
    #: horizon geometry with no horizon found: the flatness check assumes the horizon at the
    #: top of the frame and this share of the depression it gives (0 = skip the check)
    geometry_without_horizon: float = Field(default=0.5, ge=0.0, le=1.0)
    cap_width_min_m: float = Field(default=0.09, gt=0.0)
    cap_width_max_m: float = Field(default=0.15, gt=0.0)
    focal_px: float = Field(default=525.0, gt=0.0)
    camera_tilt_rad: float = Field(default=0.2618, ge=-1.5, le=1.5)
    cap_above_camera_m: float = Field(default=0.45, gt=0.0)  # mast height minus cap height
    cap_width_m: float = Field(default=0.12, gt=0.0)
    width_ratio_min: float = Field(default=0.35, gt=0.0)
    width_ratio_max: float = Field(default=2.2, gt=0.0)
    #: how much taller than a flat disc at that row the blob must be (aspect units)
    min_height_excess: float = Field(default=0.12, ge=0.0)
    #: below this predicted width the blob is too small for the geometry checks
    geometry_min_width_px: float = Field(default=12.0, ge=0.0)
    #: wave pitch can lift a far cap this far above a level camera's horizon
    horizon_margin_rad: float = Field(default=0.06, ge=0.0)
    #: the cap sits on the aMussel's dark neck: the strip below a cap is darker than the water
    neck_check: bool = False  # off by default: brittle over dark water (see the README)
    neck_darkness: float = Field(default=0.85, gt=0.0, le=2.0)
    neck_min_width_px: int = Field(default=4, ge=1)
    #: a cap's mean saturation exceeds the median of the ring around it by at least this much
    #: (0 = off): red-tinted water at dusk and dull red pads fail it
    min_sat_contrast: float = Field(default=0.0, ge=0.0, le=255.0)
    #: which blob is the cap: "learned" (each of the largest blobs scored by a small model
    #: trained on our renderers' frames, ``scorer.py``, the checks above among its inputs;
    #: the best one when it scores ``score_min``; the default since stop 51) or "rules"
    #: (the largest that passes every check, the paper's way)
    selection: Literal["rules", "learned"] = "learned"
    #: learned selection: the scorer's JSON file ("" = the shipped one)
    scorer_path: str = ""
    #: learned selection: the lowest score that is a detection (None = the file's threshold)
    score_min: float | None = Field(default=None, ge=0.0, le=1.0)
    #: IR mode: intensity threshold of the reflective tape
    ir_threshold: int = Field(default=200, ge=0, le=255)

    @model_validator(mode="after")
    def _scorer_loads(self) -> HueParams:
        """A learned selection whose scorer file cannot be used is a bad setting, said where
        settings are checked (a service's start, ``--set``), not a crash later."""
        if self.selection == "learned":
            from swarmdock.services.hue.scorer import ScorerError, scorer_at

            try:
                scorer_at(self.scorer_path)
            except ScorerError as exc:
                raise ValueError(str(exc)) from None
        return self
