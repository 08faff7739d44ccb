"""The tracking filter: an EKF (filterpy) on [ex, ey, vx, vy] with a constant-velocity model,
fusing the hue and network detections by inverse-variance weighting (SPEC equations 9-14).

Late measurements (the network's answer for a frame arrives a frame or more after the hue
detector's) are handled by **buffer and replay**: every cycle keeps its measurements and the
state before it; a measurement whose capture time falls into an already processed cycle is
added there and the filter re-runs from that cycle to now. Nothing stale is ever fused as if it
were current; measurements older than the replay window are discarded (and counted).

Heuristics: measurements taken while the pan moves are ignored; outputs outside [-1, 1] are not
valid; the output becomes valid only after N consecutive cycles with a detection (N = 6 calm,
3 turbulent; ``confirm_max_gap_cycles`` lets gaps of that many cycles not break the run);
more than 3 s without any measurement flushes and re-initialises the filter.

Beyond the paper, for cameras that are not the twin: each measurement is gated by its innovation
(its distance from the predicted track); each source's variance is scaled by its
measured reliability (the share of its recent measurements a confirmed track accepted) and by
its measured scatter (``_note_scatter``: a detector that jitters more than the ones the process
noise was chosen for is smoothed, not followed); hue and
network are averaged only when they agree, else the preferred source (the network) is taken;
several cycles of gated-out measurements drop the track to re-acquire (at once, when only the
other detector built it and the preferred one sees the target elsewhere); a track with no
accepted detection for ``max_coast_cycles`` is not valid, nor one the preferred detector, while
it reports, has not seen for ``preferred_lapse_cycles``, nor one it built alone, while the other
reports and never agreed, at a mean score under ``solo_min_score``. Each cycle's prediction moves with the
aPad's own turn since the cycle before (from the IMU, given the camera's geometry). Pure numpy +
filterpy, no Zenoh.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter
from numpy.typing import NDArray

from swarmdock.services.fusion.params import FilterParams

H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
_EYE2 = np.eye(2)


def _h_jacobian(_x: NDArray[np.float64]) -> NDArray[np.float64]:
    return H


def _hx(x: NDArray[np.float64]) -> NDArray[np.float64]:
    out: NDArray[np.float64] = H @ x
    return out


def constant_velocity(
    dt_s: float, accel_noise: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """F and Q of the constant-velocity model on [ex, ey, vx, vy] over ``dt_s``, white
    acceleration noise of intensity ``accel_noise`` on each axis."""
    F = np.eye(4)
    F[0, 2] = F[1, 3] = dt_s
    Q1 = accel_noise * np.array([[dt_s**3 / 3, dt_s**2 / 2], [dt_s**2 / 2, dt_s]])
    Q = np.zeros((4, 4))
    Q[np.ix_([0, 2], [0, 2])] = Q1
    Q[np.ix_([1, 3], [1, 3])] = Q1
    return F, Q


def hue_variance(ey_norm: float, params: FilterParams) -> float:
    """(10): 0.1 at the bottom of the image (close, trusted) to 1.1 at the top. The formula;
    ``TrackingFilter._combine`` runs a copy of it inline (the tests hold the two to one)."""
    return params.hue_var_slope * (ey_norm + 1.0) + params.hue_var_offset


def level_ey(
    ey_norm: float, camera_pitch_rad: float, *, focal_px: float, up_height_px: float
) -> float:
    """The ey a level camera would have seen: undo the wave pitch of the camera at capture.

    ``camera_pitch_rad`` is the extra downward tilt of the camera (hull pitch along the camera's
    direction, positive looking further down), which moves everything up in the image.
    """
    half = up_height_px / 2.0
    below_axis_rad = math.atan2(-ey_norm * half, focal_px)
    y_level_px = focal_px * math.tan(below_axis_rad + camera_pitch_rad)
    return max(-1.0, min(1.0, -y_level_px / half))


def level(
    ex_norm: float,
    ey_norm: float,
    camera_pitch_rad: float,
    camera_roll_rad: float,
    *,
    focal_px: float,
    up_width_px: float,
    up_height_px: float,
) -> tuple[float, float]:
    """Where the camera at its mount's tilt, without the waves' pitch and roll, would have seen
    the point seen at (ex, ey): the roll about the optical axis undone first (the image turned
    back about its centre: a cap 150 px below the centre moves ~3 px sideways a degree of roll,
    which a track would otherwise follow as motion), then the pitch (the pixel's ray turned by
    it and projected again; :func:`level_ey` on ey alone when there is no roll and the point is
    on the centre column). ``camera_roll_rad``: positive turns the image's content clockwise
    about its centre (the twin's and the harbour camera's sign; see :meth:`AttitudeHistory.
    camera_attitude`)."""
    hw, hh, f = up_width_px / 2.0, up_height_px / 2.0, focal_px
    x, y = ex_norm * hw, -ey_norm * hh  # px right of and below the centre
    cr, sr = math.cos(camera_roll_rad), math.sin(camera_roll_rad)
    x, y = x * cr + y * sr, -x * sr + y * cr
    cp, sp = math.cos(camera_pitch_rad), math.sin(camera_pitch_rad)
    z = f * cp - y * sp
    if z <= 1e-6:  # turned behind the level camera: at the bottom edge, where it went
        return max(-1.0, min(1.0, ex_norm)), -1.0
    xl, yl = f * x / z, f * (y * cp + f * sp) / z
    return max(-1.0, min(1.0, xl / hw)), max(-1.0, min(1.0, -yl / hh))


def level_seen(
    ex_norm: float,
    ey_norm: float,
    camera_pitch_rad: float,
    camera_roll_rad: float | None,
    *,
    focal_px: float,
    up_width_px: float,
    up_height_px: float,
) -> tuple[float, float]:
    """:func:`level` with the roll, or the pitch alone on ey (:func:`level_ey`) when
    ``camera_roll_rad`` is None (``roll_compensation`` off): what fusion fuses, and what the
    replay scores its track against."""
    if camera_roll_rad is None:
        return ex_norm, level_ey(
            ey_norm, camera_pitch_rad, focal_px=focal_px, up_height_px=up_height_px
        )
    return level(
        ex_norm,
        ey_norm,
        camera_pitch_rad,
        camera_roll_rad,
        focal_px=focal_px,
        up_width_px=up_width_px,
        up_height_px=up_height_px,
    )


@dataclass(frozen=True)
class CameraGeometry:
    """What moving a track with the aPad's own turn needs: the upright image's size and focal
    length, and the mast's downward tilt (calibration of the vehicle, not of the twin)."""

    focal_px: float
    up_width_px: float
    up_height_px: float
    tilt_rad: float

    def turned(self, ex_norm: float, ey_norm: float, yaw_rad: float) -> tuple[float, float]:
        """Where a point seen at (ex, ey) is seen after the camera turned ``yaw_rad`` to the
        right (NED yaw, clockwise) about the vertical through it (the mast stands over the
        hull's centre; a pure rotation, whatever the point's distance): the pixel's ray,
        levelled by the tilt, turned the other way, tilted back and projected."""
        hw, hh, f = self.up_width_px / 2.0, self.up_height_px / 2.0, self.focal_px
        u, v = ex_norm * hw, -ey_norm * hh  # px right of and below the centre
        ct, st = math.cos(self.tilt_rad), math.sin(self.tilt_rad)
        x, y, z = u, v * ct + f * st, f * ct - v * st  # level frame: right, down, forward
        cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
        x, z = x * cy - z * sy, x * sy + z * cy
        v2, z2 = y * ct - z * st, y * st + z * ct
        if z2 <= 1e-6:  # turned behind the camera: off the image, far to the side it went
            return (-2.0 if yaw_rad > 0 else 2.0), ey_norm
        return f * x / z2 / hw, -f * v2 / z2 / hh


class AttitudeHistory:
    """Recent hull roll / pitch / yaw-rate samples, to look up the attitude at a frame's capture
    time and how far the hull turned between two cycles."""

    def __init__(self, keep_s: float = 2.0) -> None:
        self.keep_ns = int(keep_s * 1e9)
        self._samples: list[tuple[int, float, float, float]] = []  # (stamp, roll, pitch, r)

    def add(
        self, stamp_ns: int, roll_rad: float, pitch_rad: float, yaw_rate_radps: float = 0.0
    ) -> None:
        if self._samples and stamp_ns < self._samples[-1][0]:
            self._samples.append((stamp_ns, roll_rad, pitch_rad, yaw_rate_radps))
            self._samples.sort(key=lambda s: s[0])
        else:
            self._samples.append((stamp_ns, roll_rad, pitch_rad, yaw_rate_radps))
        cutoff = self._samples[-1][0] - self.keep_ns
        if self._samples[0][0] < cutoff:
            self._samples = [s for s in self._samples if s[0] >= cutoff]

    def yaw_change(self, t0_ns: int, t1_ns: int) -> float | None:
        """The hull's turn (rad, clockwise) from ``t0_ns`` to ``t1_ns``: the yaw rate, linear
        between samples and held 100 ms past the ends, integrated; None when not covered."""
        s = self._samples
        slack = 100_000_000
        if not s or t1_ns <= t0_ns or t0_ns < s[0][0] - slack or t1_ns > s[-1][0] + slack:
            return None

        def rate(t: int) -> float:
            if t <= s[0][0]:
                return s[0][3]
            if t >= s[-1][0]:
                return s[-1][3]
            i = next(k for k in range(1, len(s)) if s[k][0] >= t)
            (ta, *_, ra), (tb, *_, rb) = s[i - 1], s[i]
            return ra + (rb - ra) * (t - ta) / (tb - ta) if tb > ta else rb

        times = [t0_ns, *(x[0] for x in s if t0_ns < x[0] < t1_ns), t1_ns]
        rates = [rate(t) for t in times]
        return sum(
            0.5 * (rates[k] + rates[k + 1]) * (times[k + 1] - times[k]) * 1e-9
            for k in range(len(times) - 1)
        )

    def camera_pitch(self, stamp_ns: int, pan_rad: float) -> float | None:
        """Hull attitude at ``stamp_ns`` (linear interpolation) along the camera's direction."""
        att = self.camera_attitude(stamp_ns, pan_rad)
        return None if att is None else att[0]

    def camera_attitude(self, stamp_ns: int, pan_rad: float) -> tuple[float, float] | None:
        """The camera's wave pitch (positive looking further down) and roll about its optical
        axis at ``stamp_ns`` (the hull's, linear between samples, seen along the direction the
        pan turned the camera to), as the twin's camera applies them; None when not covered."""
        s = self._samples
        if not s or stamp_ns < s[0][0] - 100_000_000 or stamp_ns > s[-1][0] + 100_000_000:
            return None
        before = max((x for x in s if x[0] <= stamp_ns), default=s[0], key=lambda x: x[0])
        after = min((x for x in s if x[0] >= stamp_ns), default=s[-1], key=lambda x: x[0])
        w = 0.0 if after[0] == before[0] else (stamp_ns - before[0]) / (after[0] - before[0])
        roll = before[1] + w * (after[1] - before[1])
        pitch = before[2] + w * (after[2] - before[2])
        c, s_ = math.cos(pan_rad), math.sin(pan_rad)
        return pitch * c + roll * s_, roll * c - pitch * s_


def fuse(
    hue: tuple[float, float], nn: tuple[float, float], zeta_hue: float, zeta_nn: float
) -> tuple[tuple[float, float], float]:
    """(11)-(14): inverse-variance weighting of the two sources (same variance on x and y).
    The formula; ``TrackingFilter._combine`` runs a copy of it inline (the tests hold the two
    to one)."""
    w = zeta_hue + zeta_nn
    ex = (zeta_hue * nn[0] + zeta_nn * hue[0]) / w
    ey = (zeta_hue * nn[1] + zeta_nn * hue[1]) / w
    return (ex, ey), zeta_hue * zeta_nn / w


#: one source's measured scatter, flat (made for every source every cycle; a NamedTuple cost
#: twice as much): its last two measurements (capture time, ex, ey; oldest first, time 0 for
#: none), how many residuals it has seen, their running mean (the source's std per axis, in
#: normalised units) and what its variance is multiplied by. See ``TrackingFilter._note_scatter``
Scatter = tuple[int, float, float, int, float, float, int, float, float]
NO_SCATTER: Scatter = (0, 0.0, 0.0, 0, 0.0, 0.0, 0, 0.0, 1.0)
#: white noise of std s on each axis puts the middle of three evenly spaced points off their
#: chord by a normal of std s * sqrt(1.5) per axis, whatever the target's steady motion; the
#: sum of the two axes' absolute offsets then has the mean 2 * sqrt(1.5) * sqrt(2 / pi) * s.
#: Unevenly spaced (one cycle and two), the factor is 2 % larger: not corrected
_CHORD = 1.0 / (2.0 * math.sqrt(1.5) * math.sqrt(2.0 / math.pi))


def scatter_turned(sc: Scatter, geometry: CameraGeometry, yaw_rad: float) -> Scatter:
    """``sc`` with its stored measurements moved by the aPad's turn (as the track is)."""
    t0, x0, y0, t1, x1, y1, n, mean, scale = sc
    if t0:
        x0, y0 = geometry.turned(x0, y0, yaw_rad)
    if t1:
        x1, y1 = geometry.turned(x1, y1, yaw_rad)
    return (t0, x0, y0, t1, x1, y1, n, mean, scale)


#: residuals a source's scatter needs before it counts (and before one is clipped)
SCATTER_WARMUP = 8


def scatter_std(sc: Scatter) -> float | None:
    """The source's scatter (normalised units, a std per axis), None until it has a few."""
    return sc[7] if sc[6] >= SCATTER_WARMUP else None


def detector_of(source: str) -> str:
    """The detector a source is: the IR channel is the hue detector's (its frame clock, its
    corroboration), so the two count as one."""
    return "hue" if source == "ir" else source


class Measurement(NamedTuple):
    source: str  # hue | nn | ir
    capture_ns: int
    ex_norm: float
    ey_norm: float
    score: float | None = None  # the detector's confidence, where it gives one


#: the filter's whole state before a cycle, to replay from there (one tuple: a cycle is a few
#: tens of microseconds, and a field per item cost several of them)
_State = tuple[
    NDArray[np.float64],  # x
    NDArray[np.float64],  # P
    bool,  # initialised
    int,  # consecutive
    bool,  # confirmed
    int | None,  # last_measurement_ns
    dict[str, float],  # reliability
    int,  # gated_run
    int,  # coast
    tuple[float, float] | None,  # last_z
    bool,  # corroborated
    frozenset[str],  # fused_sources
    int,  # preferred_coast
    int | None,  # preferred_seen_ns
    dict[str, Scatter],  # scatter
    tuple[float, int],  # preferred_scores
]


@dataclass(slots=True)
class _Cycle:
    t_ns: int
    measurements: list[Measurement] = field(default_factory=list)
    before: _State | None = None
    sources: tuple[str, ...] = ()
    #: how far the aPad turned since the cycle before (rad, clockwise; from the IMU)
    yaw_change_rad: float = 0.0


#: a NamedTuple made without its generated ``__new__`` (a Python frame: 0.3 us a tuple, against
#: 0.12), for the tuples made every cycle
_new_tuple = tuple.__new__


class Estimate(NamedTuple):  # a NamedTuple: made every cycle, a third the cost of a dataclass
    t_ns: int
    valid: bool
    ex_norm: float
    ey_norm: float
    vx: float
    vy: float
    var_x: float
    var_y: float
    sources: tuple[str, ...]
    consecutive: int
    since_measurement_s: float
    reason: str


class TrackingFilter:
    def __init__(
        self,
        params: FilterParams | None = None,
        *,
        turbulent: bool = False,
        geometry: CameraGeometry | None = None,
    ) -> None:
        self.params = params or FilterParams()
        self.turbulent = turbulent
        #: with it, each cycle's prediction moves the track by the aPad's own turn (IMU)
        self.geometry = geometry
        self.ekf = ExtendedKalmanFilter(dim_x=4, dim_z=2)
        self.history: list[_Cycle] = []
        self.pending: list[Measurement] = []  # newer than the last cycle
        self._pending_newest_ns = -1  # the newest capture time in it (-1: none)
        self.counts = {
            "ignored_pan_moving": 0,
            "discarded_too_late": 0,
            "replays": 0,
            "flushes": 0,
            "gated": 0,
            "disagreements": 0,
            "regates": 0,
            "handovers": 0,
        }
        #: measured reliability per source (hue / ir / nn), 1 until a confirmed track judged it
        self.reliability: dict[str, float] = {}
        #: measured scatter per source (hue / ir / nn), of the measurements fused
        self.scatter: dict[str, Scatter] = {}
        #: three of a source's measurements this close make a chord (half a cycle of slack);
        #: 0: no scatter measured
        p = self.params
        self._scatter_span_ns = (
            int((p.scatter_span_cycles + 0.5) * p.cycle_s * 1e9) if p.scatter_window else 0
        )
        self._scatter_consts = (
            p.scatter_ref_norm,
            1.0 / max(1, p.scatter_window),
            p.scatter_scale_max,
        )
        #: how far back cycles are kept for a replay, how old a frame is past replaying, and
        #: how long a detector may be silent and still count as listening (ns; read every cycle)
        self._history_ns = int((p.replay_window_s + p.cycle_s) * 1e9)
        self._replay_ns = int(p.replay_window_s * 1e9)
        self._listening_ns = p.solo_after_s * 1e9
        #: the newest capture time each source reported on (found or not): who is listening
        self.heard: dict[str, int] = {}
        self._fq: dict[float, tuple[np.ndarray, np.ndarray]] = {}  # F, Q per cycle length
        self._reset_state()

    # --- state ------------------------------------------------------------------------------
    def _reset_state(self) -> None:
        self.initialised = False
        self.consecutive = 0
        self.confirmed = False
        self.last_measurement_ns: int | None = None
        self.gated_run = 0  # cycles in a row whose every measurement the gate refused
        self.last_z: tuple[float, float] | None = None  # the last fused measurement
        self.corroborated = False  # both detectors agreed on this track at least once
        #: which detectors this track was built from (replaced, never changed in place: a
        #: cycle's state keeps it without a copy)
        self.fused_sources: frozenset[str] = frozenset()
        self.coast = 0  # cycles since a measurement was fused
        self.preferred_coast = 0  # cycles since the preferred detector's was
        #: the cycle (capture time) in which the preferred detector's measurement was last fused
        self.preferred_seen_ns: int | None = None
        #: the sum and count of the preferred detector's scores fused into this track before
        #: the detectors agreed on it (``solo_min_score``)
        self.preferred_scores: tuple[float, int] = (0.0, 0)
        self.ekf.x = np.zeros(4)
        self.ekf.P = np.eye(4)

    @property
    def required_consecutive(self) -> int:
        p = self.params
        return p.consecutive_turbulent if self.turbulent else p.consecutive_calm

    # --- input ------------------------------------------------------------------------------
    def _beyond_replay_window(self, capture_ns: int) -> bool:
        """A frame this old is past replaying: a measurement of it would be discarded."""
        history = self.history
        return bool(history) and capture_ns <= history[-1].t_ns - self._replay_ns

    def heard_from(self, source: str, capture_ns: int) -> None:
        """``source`` reported on the frame captured at ``capture_ns`` (a detection or none),
        in time to be fused. A report older than the replay window tells nothing of the track:
        its detection would be discarded, so a detector that falls that far behind (starved of
        the CPU) counts as silent, and after ``solo_after_s`` the other one holds a track alone.
        Before, it counted as listening while none of its detections was fused, and the hue
        detector's track waited for its corroboration for ever."""
        if self._beyond_replay_window(capture_ns):
            return
        key = detector_of(source)
        self.heard[key] = max(capture_ns, self.heard.get(key, capture_ns))

    def _both_listening(self, t_ns: int) -> bool:
        window, heard = self._listening_ns, self.heard
        return (
            "hue" in heard
            and "nn" in heard
            and t_ns - heard["hue"] <= window
            and t_ns - heard["nn"] <= window
        )

    def add(
        self,
        source: str,
        capture_ns: int,
        ex_norm: float,
        ey_norm: float,
        *,
        pan_moving: bool = False,
        score: float | None = None,
    ) -> str:
        """Offer a detection (``score``: the detector's confidence in it, where it gives one);
        returns "" when taken, else why it was not."""
        if pan_moving:
            self.counts["ignored_pan_moving"] += 1
            return "taken while the pan was moving"
        history = self.history
        last_ns = history[-1].t_ns if history else None
        # heard_from, inline: every detection of every frame comes here
        if last_ns is None or capture_ns > last_ns - self._replay_ns:
            key, heard = "hue" if source == "ir" else source, self.heard
            if capture_ns > heard.get(key, capture_ns - 1):
                heard[key] = capture_ns
        meas = _new_tuple(Measurement, (source, capture_ns, ex_norm, ey_norm, score))
        if last_ns is None or capture_ns > last_ns:
            self.pending.append(meas)
            if capture_ns > self._pending_newest_ns:
                self._pending_newest_ns = capture_ns
            return ""
        # it belongs to a cycle already run: replay from there, if it is still in the window
        if self._beyond_replay_window(capture_ns) or capture_ns <= self.history[0].t_ns - int(
            self.params.cycle_s * 1e9
        ):
            self.counts["discarded_too_late"] += 1
            return "older than the replay window"
        for idx, cyc in enumerate(self.history):
            prev_t = (
                self.history[idx - 1].t_ns if idx > 0 else cyc.t_ns - int(self.params.cycle_s * 1e9)
            )
            if prev_t < capture_ns <= cyc.t_ns:
                cyc.measurements.append(meas)
                self.counts["replays"] += 1
                self._replay_from(idx)
                return ""
        self.counts["discarded_too_late"] += 1
        return "no cycle for its capture time"

    # --- cycles -----------------------------------------------------------------------------
    def step(self, t_ns: int, *, yaw_change_rad: float = 0.0) -> Estimate:
        """Run the cycle ending at ``t_ns`` (capture timeline) with the pending measurements;
        ``yaw_change_rad``: the aPad's turn since the cycle before (clockwise, from the IMU)."""
        mine = self.pending
        if self._pending_newest_ns <= t_ns:  # all of them (nearly every cycle)
            self.pending, self._pending_newest_ns = [], -1
        else:
            mine = [m for m in mine if m.capture_ns <= t_ns]
            self.pending = [m for m in self.pending if m.capture_ns > t_ns]
            self._pending_newest_ns = max(m.capture_ns for m in self.pending)
        cyc = _Cycle(t_ns, mine, yaw_change_rad=yaw_change_rad)
        history = self.history
        history.append(cyc)
        oldest_ns = t_ns - self._history_ns
        while len(history) > 1 and history[0].t_ns < oldest_ns:
            history.pop(0)
        return self._run(cyc, history[-2].t_ns if len(history) > 1 else None)

    def _replay_from(self, idx: int) -> None:
        first = self.history[idx]
        assert first.before is not None
        (
            x,
            P,
            self.initialised,
            self.consecutive,
            self.confirmed,
            self.last_measurement_ns,
            reliability,
            self.gated_run,
            self.coast,
            self.last_z,
            self.corroborated,
            fused_sources,
            self.preferred_coast,
            self.preferred_seen_ns,
            scatter,
            self.preferred_scores,
        ) = first.before
        self.ekf.x, self.ekf.P = x.copy(), P.copy()
        self.scatter = dict(scatter)
        self.reliability = dict(reliability)
        self.fused_sources = fused_sources
        for j in range(idx, len(self.history)):
            self._run(self.history[j], self.history[j - 1].t_ns if j > 0 else None)

    def latest(self) -> Estimate:
        return self._estimate(self.history[-1]) if self.history else self._estimate(_Cycle(0))

    def _run(self, cyc: _Cycle, prev_t_ns: int | None) -> Estimate:
        p = self.params
        # x and P by reference: filterpy and _turn replace them, never write into them
        cyc.before = (
            self.ekf.x,
            self.ekf.P,
            self.initialised,
            self.consecutive,
            self.confirmed,
            self.last_measurement_ns,
            dict(self.reliability),
            self.gated_run,
            self.coast,
            self.last_z,
            self.corroborated,
            self.fused_sources,
            self.preferred_coast,
            self.preferred_seen_ns,
            dict(self.scatter),
            self.preferred_scores,
        )
        if self.initialised:
            dt = max(1e-3, (cyc.t_ns - prev_t_ns) * 1e-9) if prev_t_ns is not None else p.cycle_s
            # _predict, inline with its cache's hit (every cycle)
            ekf, dt = self.ekf, round(dt, 6)
            ekf.F, ekf.Q = self._fq.get(dt) or self._transition(dt)
            ekf.predict()
            if cyc.yaw_change_rad and self.geometry is not None:
                self._turn(cyc.yaw_change_rad)
        if cyc.yaw_change_rad and self.geometry is not None and self.scatter:
            g, yaw = self.geometry, cyc.yaw_change_rad
            self.scatter = {s: scatter_turned(sc, g, yaw) for s, sc in self.scatter.items()}
        z, var, sources, preferred_score = self._combine(cyc.measurements)
        cyc.sources = sources
        if z is not None:
            if not self.initialised:
                self.ekf.x = np.array([z[0], z[1], 0.0, 0.0])
                self.ekf.P = np.diag([var, var, p.init_velocity_var, p.init_velocity_var])
                self.initialised = True
            else:
                self.ekf.update(np.array(z), HJacobian=_h_jacobian, Hx=_hx, R=_EYE2 * var)
            self.consecutive += 1
            self.coast = 0
            seen = False
            for s in sources:
                s = "hue" if s == "ir" else s  # detector_of, inline
                seen = seen or s == p.prefer_on_disagreement
                if s not in self.fused_sources:
                    self.fused_sources = self.fused_sources | {s}
            self.preferred_coast = 0 if seen else self.preferred_coast + 1
            if seen:
                self.preferred_seen_ns = cyc.t_ns
                if preferred_score is not None and not self.corroborated:
                    total, n = self.preferred_scores
                    self.preferred_scores = (total + preferred_score, n + 1)
            self.last_z = z
            self.last_measurement_ns = cyc.t_ns
            if self.consecutive >= (
                p.consecutive_turbulent if self.turbulent else p.consecutive_calm
            ):  # required_consecutive, inline
                self.confirmed = True
        else:
            self.coast += 1
            if self.coast > p.confirm_max_gap_cycles:
                self.consecutive = 0
            self.preferred_coast += 1
            if (
                self.last_measurement_ns is not None
                and (cyc.t_ns - self.last_measurement_ns) * 1e-9 > p.discontinuation_s
            ):
                self.counts["flushes"] += 1
                self._reset_state()
        return self._estimate(cyc)

    def _turn(self, yaw_rad: float) -> None:
        """Move the track (and the gate's centre) with the aPad's own turn: a cap the camera
        turns away from sweeps across the image, and a coasting constant-velocity track would
        stay behind (a harbour video's track coasted 10 cycles where the cap had gone)."""
        assert self.geometry is not None
        x = self.ekf.x
        ex, ey = self.geometry.turned(float(x[0]), float(x[1]), yaw_rad)
        self.ekf.x = np.array([ex, ey, x[2], x[3]])  # a new array: cycles keep the old one
        if self.last_z is not None:
            self.last_z = self.geometry.turned(*self.last_z, yaw_rad)

    def _transition(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """F and Q of the constant-velocity model for ``dt`` (built once per cycle length:
        nearly every cycle has the same one, and building them was a third of a cycle)."""
        cached = self._fq.get(dt)
        if cached is not None:
            return cached
        F, Q = constant_velocity(dt, self.params.accel_noise)
        F.flags.writeable = Q.flags.writeable = False  # shared between cycles
        if len(self._fq) > 64:  # irregular cycles (replays, gaps): keep the cache small
            self._fq.clear()
        self._fq[dt] = (F, Q)
        return F, Q

    def scatter_report(self) -> dict[str, dict[str, float]]:
        """Per source, its measured scatter (a std, normalised units) and the factor on its
        variance, once measured (the service's status: what a real camera's detectors do)."""
        return {
            s: {"std": round(std, 5), "scale": round(sc[8], 2)}
            for s, sc in self.scatter.items()
            if (std := scatter_std(sc)) is not None
        }

    def _note_scatter(self, *ms: Measurement) -> None:
        """The measurements the cycle fuses join their sources' scatter: how far the middle of
        a source's last three lies from the chord through the other two (all three within the
        span; the aPad's turn taken out by :func:`scatter_turned`), in a running mean over about
        ``scatter_window`` of them, each clipped at 3x the mean so far (a detector that jumps
        to another object, or a manoeuvre, moves it by little). Inline arithmetic, no list, no
        sort: it runs for every source every cycle."""
        span_ns = self._scatter_span_ns
        if not span_ns:
            return
        scatter, (ref, inv_window_floor, most) = self.scatter, self._scatter_consts
        for m in ms:
            t_ns, ex, ey = m.capture_ns, m.ex_norm, m.ey_norm
            t0, x0, y0, t1, x1, y1, n, mean, scale = scatter.get(m.source, NO_SCATTER)
            if 0 < t0 < t1 < t_ns and t_ns - t0 <= span_ns:
                w = (t_ns - t1) / (t_ns - t0)
                v = 1.0 - w
                off = (abs(x1 - w * x0 - v * ex) + abs(y1 - w * y0 - v * ey)) * _CHORD
                n += 1
                if n > SCATTER_WARMUP and off > 3.0 * mean and off > 3.0 * ref:
                    off = 3.0 * (mean if mean > ref else ref)
                mean += (off - mean) * (1.0 / n if 1.0 / n > inv_window_floor else inv_window_floor)
                scale = 1.0 if n < SCATTER_WARMUP or mean <= ref else min(most, (mean / ref) ** 2)
                scatter[m.source] = (t1, x1, y1, t_ns, ex, ey, n, mean, scale)
            elif 0 < t1 < t_ns and t_ns - t1 <= span_ns:
                scatter[m.source] = (t1, x1, y1, t_ns, ex, ey, n, mean, scale)
            else:
                scatter[m.source] = (0, 0.0, 0.0, t_ns, ex, ey, n, mean, scale)

    def _gate(self, m: Measurement) -> bool:
        """True when ``m`` is within the gate around the last fused measurement."""
        if self.last_z is None:
            return True
        p = self.params
        reach = p.gate_norm + p.gate_growth_norm * self.coast
        return math.hypot(m.ex_norm - self.last_z[0], m.ey_norm - self.last_z[1]) <= reach

    def _tentative_of_the_other(self) -> bool:
        """Only the non-preferred detector built this track, and they never agreed on it."""
        p = self.params
        preferred = p.prefer_on_disagreement
        return p.corroborate and not self.corroborated and preferred not in self.fused_sources

    def _needs_corroboration(self, t_ns: int) -> bool:
        """A track only the non-preferred detector built, while the preferred one is reporting
        and has not agreed with it, is not valid (a red buoy for hue, a prong for the network)."""
        return self._tentative_of_the_other() and self._both_listening(t_ns)

    def _weak_alone(self, t_ns: int) -> float | None:
        """The mean score of a track the preferred detector built alone, while the other one
        reports and has never agreed with it, when that mean is under ``solo_min_score``: a
        look-alike the network keeps finding (a red board, a puck) at a middling score would
        otherwise become the track. None when the rule does not apply."""
        p = self.params
        total, n = self.preferred_scores
        if not (p.corroborate and p.solo_min_score > 0 and n and not self.corroborated):
            return None
        mean = total / n
        if mean >= p.solo_min_score or not self._both_listening(t_ns):
            return None
        return mean

    def _alone(self, t_ns: int) -> str:
        """Why a track the detectors never agreed on is not valid ("": it is)."""
        if self._needs_corroboration(t_ns):
            return "seen by one detector alone while the preferred one sees nothing there"
        weak = self._weak_alone(t_ns)
        if weak is not None:
            return (
                f"seen by the {self.params.prefer_on_disagreement} detector alone at a mean "
                f"score {weak:.2f}, under solo_min_score {self.params.solo_min_score:g}"
            )
        return ""

    def _preferred_lapsed(self, t_ns: int) -> bool:
        """While both detectors report, the preferred one last saw this track more than
        ``preferred_lapse_cycles`` ago, and it has looked at frames that far past its last
        sighting and not seen it there: the other one holds it on something else. A preferred
        detector that looks at fewer frames (slower, behind) is no evidence until it has looked;
        before, a network answering one frame in six lapsed a track it saw in every one."""
        p = self.params
        if not (
            p.corroborate
            and self.preferred_coast > p.preferred_lapse_cycles
            and self._both_listening(t_ns)
        ):
            return False
        seen, looked = self.preferred_seen_ns, self.heard.get(p.prefer_on_disagreement)
        if seen is None or looked is None:
            return True
        return looked - seen >= (p.preferred_lapse_cycles - 0.5) * p.cycle_s * 1e9

    def _prefer(self, cands: list[tuple[Measurement, float]]) -> list[tuple[Measurement, float]]:
        """Of hue and network that disagree, the preferred one; the other, counted against its
        reliability once a confirmed track judges (it was wrong this time, as far as we know)."""
        self.counts["disagreements"] += 1
        keep, drop = cands if self.params.prefer_on_disagreement == "hue" else cands[::-1]
        if self.confirmed:
            self._judge(drop[0].source, False)
        return [keep]

    def _disagree(self, a: Measurement, b: Measurement) -> bool:
        return math.hypot(a.ex_norm - b.ex_norm, a.ey_norm - b.ey_norm) > self.params.agree_max_norm

    def _judge(self, source: str, accepted: bool) -> None:
        a = self.params.reliability_rate
        self.reliability[source] = (1 - a) * self.reliability.get(source, 1.0) + a * accepted

    def _combine(
        self, ms: list[Measurement]
    ) -> tuple[tuple[float, float] | None, float, tuple[str, ...], float | None]:
        """The cycle's measurement and variance: the three cases of SPEC (hue, nn, both), each
        source gated against the track, weighted by its reliability, fused only if they agree;
        with the sources fused and the preferred one's score, when it was one of them."""
        p = self.params
        hue: Measurement | None = None
        nn: Measurement | None = None
        for m in ms:  # the newest of each source (the first of equals)
            if m.source == "nn":
                if nn is None or m.capture_ns > nn.capture_ns:
                    nn = m
            elif m.source in ("hue", "ir") and (hue is None or m.capture_ns > hue.capture_ns):
                hue = m
        if hue is None and nn is None:
            return None, 0.0, (), None
        # each source's variance (SPEC (9), or (10) as hue_variance gives it) divided by its
        # measured reliability squared and multiplied by its measured scatter's scale (inline:
        # twice a cycle)
        floor, reliability, scatter = p.reliability_floor, self.reliability, self.scatter
        cands: list[tuple[Measurement, float]] = []
        for one in (hue, nn):
            if one is not None:
                if one.source == "nn":
                    base = p.zeta_nn
                else:
                    base = p.hue_var_slope * (one.ey_norm + 1.0) + p.hue_var_offset
                rel = reliability.get(one.source, 1.0)
                if rel < floor:
                    rel = floor
                sc = scatter.get(one.source)
                cands.append((one, base / rel**2 * (sc[8] if sc is not None else 1.0)))
        if (
            self.initialised
            and p.corroborate
            and not self.corroborated
            and len(cands) == 2
            and self._disagree(cands[0][0], cands[1][0])
        ):
            # a tentative track the detectors do not agree on follows the preferred one
            cands = self._prefer(cands)
            if not self._gate(cands[0][0]):
                self._reset_state()  # and starts over where that one sees the target
        if self.initialised:
            # each candidate gated and, once the track is confirmed, judged (_gate and _judge,
            # inline: twice a cycle)
            last_z, confirmed, rate = self.last_z, self.confirmed, p.reliability_rate
            reach = p.gate_norm + p.gate_growth_norm * self.coast
            passed = []
            for c in cands:
                m = c[0]
                ok = (
                    last_z is None
                    or math.hypot(m.ex_norm - last_z[0], m.ey_norm - last_z[1]) <= reach
                )
                if ok:
                    passed.append(c)
                if confirmed:
                    reliability[m.source] = (1 - rate) * reliability.get(m.source, 1.0) + rate * ok
            if len(passed) < len(cands):
                self.counts["gated"] += len(cands) - len(passed)
            if (
                not passed
                and self._tentative_of_the_other()
                and any(detector_of(m.source) == p.prefer_on_disagreement for m, _ in cands)
            ):
                # a track the other detector alone built (hue on a buoy) yields at once to the
                # preferred one's measurement elsewhere, without waiting out the regate cycles
                self.counts["handovers"] += 1
                self._reset_state()
            elif not passed:
                self.gated_run += 1
                if self.gated_run < p.regate_cycles:
                    return None, 0.0, (), None
                self.counts["regates"] += 1  # the track lost its target: start over
                self._reset_state()
            else:
                self.gated_run = 0
                cands = passed
        if len(cands) == 2:
            (h, vh), (n, vn) = cands
            hx, hy, nx, ny = h.ex_norm, h.ey_norm, n.ex_norm, n.ey_norm
            if math.hypot(hx - nx, hy - ny) > p.agree_max_norm:  # _disagree, inline
                cands = self._prefer(cands)
            else:
                self.corroborated = True
                w = vh + vn  # fuse, inline: (11)-(14)
                z = ((vh * nx + vn * hx) / w, (vh * ny + vn * hy) / w)
                self._note_scatter(h, n)
                preferred = n if p.prefer_on_disagreement == "nn" else h
                return z, vh * vn / w, (h.source, "nn"), preferred.score
        m, v = cands[0]
        self._note_scatter(m)
        own = detector_of(m.source) == p.prefer_on_disagreement
        return (m.ex_norm, m.ey_norm), v, (m.source,), m.score if own else None

    def _estimate(self, cyc: _Cycle) -> Estimate:
        ex, ey, vx, vy = self.ekf.x.tolist()  # floats at once, not numpy scalars one by one
        P = self.ekf.P
        since = (
            (cyc.t_ns - self.last_measurement_ns) * 1e-9
            if self.last_measurement_ns is not None
            else float("inf")
        )
        reason = ""
        if not self.initialised:
            reason = "no target"
        elif not self.confirmed:
            reason = f"{self.consecutive}/{self.required_consecutive} detections in a row"
        elif self.coast > self.params.max_coast_cycles:
            reason = f"no detection for {self.coast} cycles"
        elif not self.corroborated and (alone := self._alone(cyc.t_ns)):
            reason = alone
        elif self._preferred_lapsed(cyc.t_ns):
            reason = (
                f"the preferred detector ({self.params.prefer_on_disagreement}) has not seen "
                f"it for {self.preferred_coast} cycles"
            )
        elif not (-1.0 <= ex <= 1.0 and -1.0 <= ey <= 1.0):
            reason = "estimate outside the image"
        return _new_tuple(
            Estimate,
            (
                cyc.t_ns,
                reason == "",
                min(1.0, max(-1.0, ex)),
                min(1.0, max(-1.0, ey)),
                vx,
                vy,
                P.item(0, 0),
                P.item(1, 1),
                cyc.sources,
                self.consecutive,
                min(since, 1e6),
                reason,
            ),
        )
