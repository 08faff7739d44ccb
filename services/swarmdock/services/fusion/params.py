"""Parameters of the fusion core: plain pydantic, no Zenoh, no service settings."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field


class FilterParams(BaseModel):
    """The tracking filter of SPEC.md (equations 9-14 and the four heuristics)."""

    model_config = ConfigDict(extra="forbid")
    cycle_s: float = Field(default=0.1, gt=0.0, le=1.0)  # 10 Hz
    zeta_nn: float = Field(default=0.075, gt=0.0)  # (9)
    hue_var_slope: float = Field(default=0.5, ge=0.0)  # (10): 0.5 * (ey + 1) + 0.1
    hue_var_offset: float = Field(default=0.1, gt=0.0)
    #: white-noise acceleration spectral density of the constant-velocity model, in the units of
    #: SPEC's variances (norm^2/s^3). Those variances (0.075 and up, a std of 0.27+) are relative
    #: weights, some 100x the detectors' real scatter (~0.003-0.03 on the lake camera), and only
    #: the ratio Q / R sets the gain: at 1.0 the track lagged a turning cap by up to 0.2 (fused
    #: RMSE of ex 0.04-0.07 where the network alone had 0.002-0.005). 300 was chosen on our own
    #: lake videos (`swarmdock replay`, README); 1000 follows the network a little closer and
    #: smooths nothing
    accel_noise: float = Field(default=300.0, gt=0.0)
    init_velocity_var: float = Field(default=0.5, gt=0.0)
    consecutive_calm: int = Field(default=6, ge=1)
    consecutive_turbulent: int = Field(default=3, ge=1)
    #: confirmation: a run of cycles without a detection this long or shorter does not reset
    #: the N in a row (the M-of-N confirmation of radar trackers); 0 is SPEC's N consecutive.
    #: In haze and fog the network finds a near cap in every other frame or so, and with 0 the
    #: track waited 2.2-2.6 s for six in a row; with 2, 0-1.2 s, and no valid cycle while no
    #: cap was in view on any of our eight videos (`swarmdock replay` figures in the README)
    confirm_max_gap_cycles: int = Field(default=2, ge=0)
    discontinuation_s: float = Field(default=3.0, gt=0.0)
    #: late (network) measurements are replayed into the past cycle they belong to, up to this
    #: far back; older ones are discarded and counted
    replay_window_s: float = Field(default=1.0, ge=0.0)
    #: innovation gate: a measurement further than this (normalised units) from the last fused
    #: one, plus ``gate_growth_norm`` per cycle since, is not fused. Measured from the last
    #: measurement, not the prediction: SPEC's variances (0.075 to 1.1) are relative weights,
    #: far wider than the detectors' real scatter, so the filter lags a fast target and a
    #: chi-square gate on those variances would pass anything in the image
    gate_norm: float = Field(default=0.25, gt=0.0)
    gate_growth_norm: float = Field(default=0.05, ge=0.0)
    #: this many cycles in a row with every measurement gated out: the track is dropped and
    #: re-acquired from the measurements (the target jumped, or the track was on something else)
    regate_cycles: int = Field(default=5, ge=1)
    #: hue and network further apart than this (normalised units) do not see the same thing:
    #: without a track to judge by, the preferred source is taken, never their average
    agree_max_norm: float = Field(default=0.15, gt=0.0)
    #: the network trained on the lake camera finds the cap where hue takes a red buoy or dusk
    #: water (README figures); hue was preferred while the network only knew the twin
    prefer_on_disagreement: Literal["hue", "nn"] = "nn"
    #: a track is valid only once both detectors agreed on it, while both are reporting (each
    #: sent a result, found or not, within ``solo_after_s``); a detector that fell silent leaves
    #: the other to track alone. Until then the track is tentative: a disagreement moves it to
    #: the preferred source at once
    corroborate: bool = True
    solo_after_s: float = Field(default=2.0, gt=0.0)
    #: each source's reliability is the running share of its measurements that passed the gate
    #: of a confirmed track (weight of each new outcome); its variance is divided by it squared
    reliability_rate: float = Field(default=0.1, gt=0.0, le=1.0)
    reliability_floor: float = Field(default=0.1, gt=0.0, le=1.0)
    #: each source's measured scatter: how far the middle of each three of its fused
    #: measurements (within ``scatter_span_cycles``, the aPad's turn taken out) lies from the
    #: chord through the other two, in a running mean over about ``scatter_window`` of them,
    #: each clipped at 3x the mean so far (0: not measured). SPEC's variances only weigh the
    #: sources against each other, and ``accel_noise`` was chosen for detectors that scatter
    #: ~0.001 (ours on our renderers' videos: medians 0.0009-0.0019, at most 0.0036). A source
    #: that scatters more than ``scatter_ref_norm`` has its variance multiplied by
    #: (scatter / ref)^2, up to ``scatter_scale_max``: the track then smooths a jittery
    #: detector instead of following it. At or below the reference nothing changes
    scatter_window: int = Field(default=16, ge=0, le=256)
    scatter_span_cycles: int = Field(default=3, ge=1)
    scatter_ref_norm: float = Field(default=0.003, gt=0.0)
    scatter_scale_max: float = Field(default=100.0, ge=1.0)
    #: a track is valid only while some source has seen the target within this many cycles
    max_coast_cycles: int = Field(default=10, ge=0)
    #: while both detectors report, a track the preferred one has not seen for more than this
    #: many cycles is not valid, however long ago they agreed on it: after the cap left the
    #: view, hue held the track on a red fender for 1.8 s of a harbour video (README)
    preferred_lapse_cycles: int = Field(default=5, ge=0)
    #: while both detectors report, a track the preferred one built alone (the other never
    #: agreed with it) is valid only when the preferred one's mean score on it reaches this
    #: (0: off). The network's look-alikes on other cameras' water (a red board, a puck) make
    #: tracks at middling scores in every frame; its lone tracks on caps score higher. Chosen
    #: on the lake camera's stills (`eval-tracking`, stop 58): the lowest mean of a true lone
    #: track there was 0.62, its two false tracks' 0.53 and 0.60
    solo_min_score: float = Field(default=0.6, ge=0.0, le=1.0)
