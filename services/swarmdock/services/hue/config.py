from __future__ import annotations

from pydantic import Field

from swarmdock.runtime.settings import ServiceSettings
from swarmdock.services.hue.params import HueParams


class HueSettings(ServiceSettings):
    params: HueParams = Field(default_factory=HueParams)
    #: "rgb": hue thresholding; "ir": the legacy IR intensity mode (dark / night work)
    mode: str = Field(default="rgb", pattern="^(rgb|ir)$")
