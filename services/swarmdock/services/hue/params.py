"""Parameters of the hue core: plain pydantic, no Zenoh, no service settings."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class HueParams(BaseModel):
    """Every threshold of the hue detector (OpenCV HSV: hue 0..180, S and V 0..255)."""

    model_config = ConfigDict(extra="forbid")
    roi_drop_top: float = Field(default=0.25, ge=0.0, lt=1.0)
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
    #: perspective checks (the camera's calibrated geometry): a cap at a given image row has a
    #: predictable width and stands out of the water (taller than flat debris at that row)
    geometry_checks: bool = True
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
    #: IR mode: intensity threshold of the reflective tape
    ir_threshold: int = Field(default=200, ge=0, le=255)
