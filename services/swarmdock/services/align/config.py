from __future__ import annotations

from pathlib import Path

from pydantic import Field

from swarmdock.runtime.settings import ServiceSettings

#: the shipped picture of a dock's servo housing and prong bases (see README: on a real aPad,
#: replace it with a photograph of your own dock through `template_path`)
SHIPPED_TEMPLATE = Path(__file__).resolve().parent / "templates" / "dock_housing.png"


class AlignSettings(ServiceSettings):
    template_path: Path = SHIPPED_TEMPLATE
    #: measurements per second at most, and only this long after the pan came to rest
    rate_hz: float = Field(default=5.0, gt=0.0, le=30.0)
    window_s: float = Field(default=4.0, gt=0.0, le=60.0)
    #: measure only while the docking service says it takes the alignment (its state's
    #: ``aligning``: the pan phase of an attempt), once it has said so either way; off: every
    #: settled frame of the window, whatever docking does
    follow_docking: bool = True
    focal_px: float = Field(default=525.0, gt=0.0)
    strip_fraction: float = Field(default=0.22, gt=0.0, le=1.0)
    min_matches: int = Field(default=8, ge=2)
