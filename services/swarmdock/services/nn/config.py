from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, field_validator

from swarmdock.runtime.settings import ServiceSettings
from swarmdock.services.nn.params import SHIPPED_MODEL, SHIPPED_VERIFIER


class NnSettings(ServiceSettings):
    model_path: Path = SHIPPED_MODEL
    #: a second look at each candidate box on a patch at the camera's resolution (the model
    #: card's verifier); its own metadata sets the decision threshold on the combined score
    verify: bool = True
    verifier_path: Path = SHIPPED_VERIFIER
    threads: int = Field(default=1, ge=1, le=64)
    #: None: the models' own recommendation (the verifier's metadata, or without one the
    #: detector's), else 0.35
    score_threshold: float | None = Field(default=None, ge=0.0, le=1.0)
    nms_iou: float = Field(default=0.45, gt=0.0, le=1.0)
    #: ROI like the hue detector; the model's own metadata (roi_drop_top) wins when present
    roi_drop_top: float = Field(default=0.25, ge=0.0, lt=1.0)
    #: "horizon": the ROI starts just above the horizon found in each frame (all of it when
    #: none is found), never dropping more than the model was trained on; "fixed": roi_drop_top
    roi_mode: Literal["horizon", "fixed"] = "horizon"
    horizon_margin_top: float = Field(default=0.04, ge=0.0, lt=1.0)
    #: on the camera's stream, a box the verifier doubted still counts when it goes on a run
    #: (the first stage alone finding it at the same place frame after frame) that the
    #: verifier accepted in one of its frames and that has lasted this many frames (this one
    #: included; the model card, "Persistence"); 0: each frame's own decision only
    persist_frames: int = 3

    @field_validator("persist_frames")
    @classmethod
    def _two_or_off(cls, v: int) -> int:
        why = persist_frames_problem(v)
        if why is not None:
            raise ValueError(why)
        return v


#: the longest run ``persist_frames`` may ask for (3 s of frames at 10 frames/s)
PERSIST_FRAMES_MAX = 30


def persist_frames_problem(frames: int) -> str | None:
    """What is wrong with ``persist_frames`` (the setting's and ``replay``'s check), or None."""
    if frames == 1:
        return f"1 frame is no persistence: 0 (off) or 2 to {PERSIST_FRAMES_MAX}"
    if not 0 <= frames <= PERSIST_FRAMES_MAX:
        return f"0 (off) or 2 to {PERSIST_FRAMES_MAX}"
    return None
