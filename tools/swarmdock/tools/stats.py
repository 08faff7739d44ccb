"""The few statistics our figures need, from scipy: how sure a rate is, and whether two
detectors' different results on the same frames are more than chance.

A figure on a few dozen frames moves by several points with one frame: 30 of 44 caps found is
68 %, with a 95 % interval of 53-80 %. Both functions say how much of a difference is noise.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

#: a p-value under this is called a difference, over it "within chance"
ALPHA = 0.05


def wilson(successes: int, trials: int, confidence: float = 0.95) -> tuple[float, float]:
    """The Wilson score interval of a success rate (scipy's binomial test); (0, 1) for no
    trials."""
    if trials == 0:
        return 0.0, 1.0
    from scipy.stats import binomtest

    ci = binomtest(successes, trials).proportion_ci(confidence_level=confidence, method="wilson")
    return float(ci.low), float(ci.high)


@dataclass(frozen=True)
class Paired:
    """Two detectors' verdicts on the same frames (each a yes or no: a cap found, an empty
    frame firing): how many each got alone, and the exact McNemar test of that split."""

    both: int
    only_a: int
    only_b: int
    neither: int
    #: two-sided p of the discordant frames' split under "equally likely": small (< 0.05)
    #: when the difference is unlikely to be chance; 1.0 when they never disagree
    p_value: float

    @property
    def frames(self) -> int:
        return self.both + self.only_a + self.only_b + self.neither


def rate(yes: int, n: int) -> dict[str, Any]:
    """``yes`` of ``n``, its rate (0 for none) and the rate's 95 % Wilson interval."""
    low, high = wilson(yes, n)
    return {"count": yes, "of": n, "rate": yes / n if n else 0.0, "rate_95ci": [low, high]}


def mcnemar(a: list[bool], b: list[bool]) -> Paired:
    """The exact McNemar test (a binomial test on the frames where exactly one says yes)."""
    if len(a) != len(b):
        raise ValueError(f"paired verdicts need the same frames: {len(a)} against {len(b)}")
    both = sum(x and y for x, y in zip(a, b, strict=True))
    only_a = sum(x and not y for x, y in zip(a, b, strict=True))
    only_b = sum(y and not x for x, y in zip(a, b, strict=True))
    neither = len(a) - both - only_a - only_b
    p = 1.0
    if only_a + only_b:
        from scipy.stats import binomtest

        p = float(binomtest(only_a, only_a + only_b, 0.5).pvalue)
    return Paired(both, only_a, only_b, neither, min(1.0, p))


#: a frame's detections matched to its truth: (boxes that count, [(score, 1 if a true positive
#: else 0), ...]) (``evaluate.ap_matches``)
Matches = tuple[int, Sequence[tuple[float, int]]]

#: COCO's 101 recall points
_RECALLS = np.linspace(0.0, 1.0, 101)


def _ap(tp: np.ndarray, weight: np.ndarray, n_gt: float) -> float:
    """COCO's interpolated average precision of detections in score order (``tp`` 1 or 0),
    each counted ``weight`` times, against ``n_gt`` boxes."""
    if n_gt <= 0:
        return float("nan")
    tps = np.cumsum(weight * tp)
    fps = np.cumsum(weight * (1 - tp))
    recall = tps / n_gt
    precision = tps / (tps + fps + np.spacing(1))
    precision = np.maximum.accumulate(precision[::-1])[::-1]  # the envelope from the right
    at = np.searchsorted(recall, _RECALLS, side="left")
    q = np.zeros(len(_RECALLS))
    inside = at < len(precision)
    q[inside] = precision[at[inside]]
    return float(q.mean())


def _flatten(frames: Sequence[Matches]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every detection in COCO's order (frames in order, then by score, stable): tp, the frame
    it is in, and each frame's count of boxes."""
    scores, tps, owner = [], [], []
    for k, (_, found) in enumerate(frames):
        for score, tp in found:
            scores.append(score)
            tps.append(tp)
            owner.append(k)
    order = np.argsort(-np.asarray(scores, np.float64), kind="mergesort")
    n_gt = np.asarray([n for n, _ in frames], np.float64)
    return (
        np.asarray(tps, np.float64)[order],
        np.asarray(owner, np.int64)[order],
        n_gt,
    )


def average_precision(frames: Sequence[Matches]) -> float:
    """COCO's AP at the IoU the matches were made at (``coco_map``'s mAP@0.5 for one class)."""
    tp, _, n_gt = _flatten(frames)
    return max(0.0, _ap(tp, np.ones_like(tp), float(n_gt.sum())))


class _Interval:
    """``low`` and ``high``: a 95 % interval of B - A; beyond chance when it leaves out 0."""

    low: float
    high: float

    @property
    def beyond_chance(self) -> bool:
        return self.low > 0 or self.high < 0


@dataclass(frozen=True)
class ApDifference(_Interval):
    """B's average precision minus A's on the same frames, with a 95 % interval from
    resampling the frames (the paired bootstrap: both detectors' detections of a frame go in
    or out together)."""

    a: float
    b: float
    low: float
    high: float
    resamples: int

    @property
    def difference(self) -> float:
        return self.b - self.a


def _resample_counts(n: int, resamples: int, seed: int) -> np.ndarray:
    """How often each of ``n`` frames is drawn, per bootstrap resample (seeded)."""
    return np.random.default_rng(seed).multinomial(n, np.full(n, 1 / n), resamples).astype(float)


def ap_interval(
    frames: Sequence[Matches], *, resamples: int = 1000, seed: int = 0
) -> tuple[float, float]:
    """A 95 % interval of the AP from resampling the frames (the bootstrap; seeded)."""
    if not frames:
        return float("nan"), float("nan")
    tp, owner, n_gt = _flatten(frames)
    aps = [
        ap
        for c in _resample_counts(len(frames), resamples, seed)
        if not np.isnan(ap := _ap(tp, c[owner], float(c @ n_gt)))
    ]
    if not aps:
        return float("nan"), float("nan")
    low, high = np.percentile(aps, [2.5, 97.5])
    return max(0.0, float(low)), float(high)


@dataclass(frozen=True)
class RunsDifference(_Interval):
    """Several runs a side on the same frames (a retraining's seeds, say): each run's figure,
    B's mean minus A's, and a 95 % interval that counts both noises. Each of its resamples
    draws the frames (together, for every run) and, apart, each side's runs (as many as it has,
    with replacement), so a difference must stand out of how far one seed lies from another as
    well as out of which frames were labelled. With one run a side it is the paired bootstrap
    of the frames alone; with two or three it underrates the seeds' spread (they are few to
    measure it from), so the more runs a side, the fairer the interval."""

    a_runs: tuple[float, ...]
    b_runs: tuple[float, ...]
    low: float
    high: float
    resamples: int

    @property
    def a(self) -> float:
        return float(np.mean(self.a_runs))

    @property
    def b(self) -> float:
        return float(np.mean(self.b_runs))

    @property
    def difference(self) -> float:
        return self.b - self.a


#: one run's figure from how often each frame is drawn (nan when the draw leaves it undefined)
_RunFigure = Callable[[np.ndarray], float]


def _runs_difference(
    a: Sequence[Sequence[Any]],
    b: Sequence[Sequence[Any]],
    figure: Callable[[Sequence[Any]], _RunFigure],
    resamples: int,
    seed: int,
) -> RunsDifference:
    """The bootstrap of ``RunsDifference`` over runs of per-frame values, ``figure`` making
    each run's figure of the frames' draw counts."""
    lengths = {len(r) for r in (*a, *b)}
    if not a or not b or len(lengths) != 1 or 0 in lengths:
        raise ValueError(
            f"at least one run a side, all of the same frames, at least one: {len(a)} and "
            f"{len(b)} runs, frames {sorted(lengths)}"
        )
    n_frames = lengths.pop()
    fa, fb = [figure(r) for r in a], [figure(r) for r in b]
    ones = np.ones(n_frames)
    runs = np.random.default_rng([seed, 1])  # the runs' draws: apart from the frames'
    diffs = []
    for c in _resample_counts(n_frames, resamples, seed):
        pick_a = runs.integers(len(fa), size=len(fa))
        pick_b = runs.integers(len(fb), size=len(fb))
        # each run drawn once or more is worked out once
        va_k = {k: fa[k](c) for k in set(pick_a.tolist())}
        vb_k = {k: fb[k](c) for k in set(pick_b.tolist())}
        va = [va_k[int(k)] for k in pick_a]
        vb = [vb_k[int(k)] for k in pick_b]
        if not (np.isnan(va).any() or np.isnan(vb).any()):
            diffs.append(float(np.mean(vb) - np.mean(va)))
    low, high = np.percentile(diffs, [2.5, 97.5]) if diffs else (float("nan"), float("nan"))
    return RunsDifference(
        tuple(f(ones) for f in fa), tuple(f(ones) for f in fb), float(low), float(high), len(diffs)
    )


def _rate_figure(yes: Sequence[bool]) -> _RunFigure:
    v = np.asarray(yes, np.float64)
    return lambda c: float(c @ v / c.sum()) if c.sum() > 0 else float("nan")


def _ap_figure(frames: Sequence[Matches]) -> _RunFigure:
    tp, owner, n_gt = _flatten(frames)

    def ap(c: np.ndarray) -> float:
        value = _ap(tp, c[owner], float(c @ n_gt))
        return value if np.isnan(value) else max(0.0, value)

    return ap


def rate_runs_difference(
    a: Sequence[Sequence[bool]],
    b: Sequence[Sequence[bool]],
    *,
    resamples: int = 2000,
    seed: int = 0,
) -> RunsDifference:
    """A rate (caps found, empty frames firing) over several runs a side, each run a yes or no
    per frame, the frames in the same order in every run (seeded)."""
    return _runs_difference(a, b, _rate_figure, resamples, seed)


def ap_runs_difference(
    a: Sequence[Sequence[Matches]],
    b: Sequence[Sequence[Matches]],
    *,
    resamples: int = 2000,
    seed: int = 0,
) -> RunsDifference:
    """AP (``average_precision``) over several runs a side, each run's matches per frame in
    the same frame order (seeded)."""
    return _runs_difference(a, b, _ap_figure, resamples, seed)


def paired_ap_difference(
    a: Sequence[Matches], b: Sequence[Matches], *, resamples: int = 2000, seed: int = 0
) -> ApDifference:
    """How sure a difference of AP is: one run a side, the frames resampled together (seeded:
    the same frames give the same interval)."""
    d = ap_runs_difference([a], [b], resamples=resamples, seed=seed)
    return ApDifference(d.a, d.b, d.low, d.high, d.resamples)
