"""The few statistics our figures need, from scipy: how sure a rate is, and whether two
detectors' different results on the same frames are more than chance.

A figure on a few dozen frames moves by several points with one frame: 30 of 44 caps found is
68 %, with a 95 % interval of 53-80 %. Both functions say how much of a difference is noise.
"""

from __future__ import annotations

from dataclasses import dataclass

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
