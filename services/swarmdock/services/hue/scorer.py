"""A learned choice among the hue mask's blobs: which one is the cap, and is any?

The rules pick the largest blob that passes every check. On cameras with red and orange
distractors that choice is often wrong: on our lake camera a blob of the mask lies on the cap
in ~89 % of the frames with a cap, but the rules' pick is right in ~50 %. Here each of the
largest blobs is described by a few numbers the rules already look at, and a few they do not
(its colour, how it stands out of the ring of water around it, where it ranks), and a small
logistic model, trained on our renderers' labelled frames (``swarmdock train-hue-scorer``),
scores it. The best blob is the detection when its score reaches the model's threshold.

Numpy (and OpenCV for a large window's histogram): the model is a JSON file
(:class:`ScorerFile`) of standardisation, weights and a threshold, so the hue service needs no
learning library; the features are what the trainer and the detector both compute
(:func:`blob_features`), one definition for both.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

#: the shipped model (``swarmdock train-hue-scorer``'s output; its card: the hue README)
SHIPPED_SCORER = Path(__file__).resolve().parent / "models" / "hue_scorer.json"

#: how many of the largest blobs are scored (the rules look at as many)
MAX_CANDIDATES = 12

#: the features, in the model's order (the file names them, and a file whose names differ is
#: refused: a model is only valid for the features it was trained on)
FEATURES: tuple[str, ...] = (
    "log_area_px",
    "log_width_up_px",
    "aspect_up",  # upright height / width
    "fill",  # area / bounding box
    "ey_norm",
    "has_horizon",
    "below_horizon_rel",  # rows from the horizon to the blob's base / upright height
    "log_width_vs_expected",  # width over the middle of the horizon geometry's cap widths
    "flat_excess",  # aspect over a disc lying on the water at that row
    "rules_pass",  # every check of the rules passed
    # no absolute colour (mean hue, saturation or brightness): those are a renderer's palette
    # and a camera's white balance; a model that used them chose by the training camera's
    # colours and lost caps on another's. Only how the blob stands out of its surroundings:
    "sat_contrast",  # the blob's mean saturation over the ring's median
    "val_contrast",  # the same for brightness
    "val_std",  # the brightness's spread inside the blob (a lit cylinder against flat debris)
    "neck_ratio",  # the strip below the blob over the water beside it (the dark neck)
    "at_edge",  # the blob touches the ROI's edge (cut off: its shape says less)
    "rank_rel",  # its rank by area among the candidates, 0 = largest
    "area_vs_largest",
    "below_another",  # right below a blob about as wide (the rules' reflection test)
    "n_candidates_rel",
)


class ScorerError(ValueError):
    """A scorer file that cannot be used; says which file and what is wrong."""


class Layer(BaseModel):
    model_config = ConfigDict(extra="forbid")
    weight: list[list[float]]  # (out, in)
    bias: list[float]

    @model_validator(mode="after")
    def _shapes(self) -> Layer:
        if not self.weight or any(len(r) != len(self.weight[0]) for r in self.weight):
            raise ValueError("weight must be a non-empty rectangular matrix")
        if len(self.bias) != len(self.weight):
            raise ValueError(f"bias has {len(self.bias)} entries for {len(self.weight)} outputs")
        return self


class Network(BaseModel):
    """One network: standardise, then ReLU layers, the last one a single logit."""

    model_config = ConfigDict(extra="forbid")
    mean: list[float]
    scale: list[float]
    layers: list[Layer] = Field(min_length=1)

    def check(self, n_features: int) -> None:
        if len(self.mean) != n_features or len(self.scale) != n_features:
            raise ValueError(f"mean and scale need {n_features} entries, one per feature")
        if any(s <= 0 for s in self.scale):
            raise ValueError("every scale must be positive")
        width = n_features
        for i, layer in enumerate(self.layers):
            if len(layer.weight[0]) != width:
                raise ValueError(f"layer {i} takes {len(layer.weight[0])} inputs, not {width}")
            width = len(layer.weight)
        if width != 1:
            raise ValueError(f"the last layer must give one logit, not {width}")


class ScorerFile(BaseModel):
    """The model as written: networks whose logits are averaged (an ensemble of seeds: one
    network's choice of blob varies with its seed more than the ensemble's), a threshold."""

    model_config = ConfigDict(extra="forbid")
    format: str = Field(pattern="^swarmdock-hue-scorer/1$")
    features: list[str]
    networks: list[Network] = Field(min_length=1)
    #: the probability from which the best blob is a detection
    threshold: float = Field(ge=0.0, le=1.0)
    #: how it was made (datasets, seeds, figures): for the card, not used
    meta: dict[str, Any] = Field(default_factory=dict)

    @model_validator(mode="after")
    def _consistent(self) -> ScorerFile:
        for net in self.networks:
            net.check(len(self.features))
        return self


class BlobScorer:
    """Probability that a blob is the cap, for a matrix of :data:`FEATURES` rows (a scorer may
    read only some of them: ``swarmdock train-hue-scorer --without``)."""

    def __init__(self, spec: ScorerFile, source: str = "<memory>") -> None:
        if (
            not spec.features
            or len(set(spec.features)) != len(spec.features)
            or not set(spec.features) <= set(FEATURES)
        ):
            raise ScorerError(
                f"{source}: made for the features {spec.features}, this detector computes "
                f"{list(FEATURES)} (a scorer reads some of them, each once): train it again "
                "(swarmdock train-hue-scorer)"
            )
        #: the columns of a FEATURES row that the networks read, in their order
        self._columns = np.asarray([FEATURES.index(f) for f in spec.features], np.intp)
        self.spec = spec
        self.threshold = spec.threshold
        self._nets = [
            (
                np.asarray(net.mean, np.float64),
                np.asarray(net.scale, np.float64),
                [
                    (np.asarray(la.weight, np.float64), np.asarray(la.bias, np.float64))
                    for la in net.layers
                ],
            )
            for net in spec.networks
        ]
        self._folded = self._fold()

    @classmethod
    def load(cls, path: Path) -> BlobScorer:
        try:
            raw = json.loads(path.read_text())
        except OSError as exc:
            raise ScorerError(f"{path}: cannot read the hue scorer: {exc}") from exc
        except json.JSONDecodeError as exc:
            raise ScorerError(f"{path}: not JSON ({exc})") from exc
        try:
            spec = ScorerFile.model_validate(raw)
        except ValidationError as exc:
            first = exc.errors()[0]
            where = ".".join(str(p) for p in first["loc"]) or "the file"
            raise ScorerError(f"{path}: not a hue scorer: {where}: {first['msg']}") from exc
        return cls(spec, str(path))

    def probability(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """Each row's probability of lying on a cap (the networks' mean logit)."""
        if self._folded is None:
            return self.members_probability(x)
        w1, b1, w2, b2 = self._folded
        z = np.asarray(x, np.float64) @ w1.T + b1
        if w2 is not None:
            z = np.maximum(z, 0.0) @ w2.T + b2
        return _sigmoid(z[:, 0])

    def members_probability(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """The same, network by network as the file has them (what the folded form is held to)."""
        logit = np.zeros(len(x))
        x = np.asarray(x, np.float64)[:, self._columns]
        for mean, scale, layers in self._nets:
            z = (x - mean) / scale
            for i, (w, b) in enumerate(layers):
                z = z @ w.T + b
                if i < len(layers) - 1:
                    z = np.maximum(z, 0.0)
            logit += z[:, 0]
        return _sigmoid(logit / len(self._nets))

    def _fold(self) -> tuple[Any, Any, Any, Any] | None:
        """The ensemble as one network: each member's standardisation folded into its first
        layer, the first layers side by side, the second ones averaged; a frame's blobs then
        cost two products instead of ten (the same function; rounding aside). None where the
        members are not all one or two layers deep."""
        depths = {len(layers) for _, _, layers in self._nets}
        if depths not in ({1}, {2}):
            return None
        k = len(self._nets)
        firsts = []
        for mean, scale, layers in self._nets:
            w, b = layers[0]
            w_std = w / scale
            # read from whole FEATURES rows: a column the scorer does not read weighs 0
            w_full = np.zeros((w.shape[0], len(FEATURES)))
            w_full[:, self._columns] = w_std
            firsts.append((w_full, b - w_std @ mean))
        if depths == {1}:
            return (
                sum(w for w, _ in firsts) / k,
                sum(b for _, b in firsts) / k,
                None,
                None,
            )
        w1 = np.vstack([w for w, _ in firsts])
        b1 = np.concatenate([b for _, b in firsts])
        w2 = np.hstack([layers[1][0] for _, _, layers in self._nets]) / k
        b2 = np.asarray([sum(float(layers[1][1][0]) for _, _, layers in self._nets) / k])
        return w1, b1, w2, b2


def _sigmoid(logit: NDArray[np.float64]) -> NDArray[np.float64]:
    z = np.clip(logit, -40.0, 40.0)
    return np.asarray(1.0 / (1.0 + np.exp(-z)), np.float64)


_CACHE: dict[str, BlobScorer] = {}


def scorer_at(path: str) -> BlobScorer:
    """The scorer in ``path`` ("" = the shipped one), loaded once per process."""
    key = path or str(SHIPPED_SCORER)
    if key not in _CACHE:
        _CACHE[key] = BlobScorer.load(Path(key))
    return _CACHE[key]


@dataclass(frozen=True)
class Geometry:
    """What the features need of the horizon geometry (the detector's parameters)."""

    cap_width_mid_m: float
    mast_mid_m: float
    focal_max_widths: float


def _histogram_median(hist: NDArray[Any]) -> float:
    """The median of the values a 256-bin histogram counts (``np.median``'s, exactly: the
    middle value, or the mean of the two middle ones)."""
    counts = hist.cumsum()
    n = int(counts[-1])
    lo, hi = counts.searchsorted(((n - 1) // 2, n // 2), side="right")
    return (int(lo) + int(hi)) / 2


def _mean(values: NDArray[np.uint8]) -> np.float64:
    """numpy's own step for ``values.mean()``: a float64 pairwise sum over the count."""
    return np.add.reduce(values, dtype=np.float64) / values.size  # type: ignore[no-any-return]


def mean_u8(values: NDArray[np.uint8]) -> float:
    """``values.mean()`` of 8-bit values, bit for bit, without its Python wrapper (which costs
    more than the arithmetic on a blob's pixels)."""
    return float(_mean(values))


def mean_std_u8(values: NDArray[np.uint8]) -> tuple[float, float]:
    """``values.mean()`` and ``values.std()`` of 8-bit values, bit for bit, with the sum taken
    once: numpy's own steps for them (the mean; the squared deviations from it summed the same
    way), without their Python wrappers. The shipped scorer was trained on these exact values."""
    mean = _mean(values)
    dev = np.subtract(values, mean, dtype=np.float64)
    return float(mean), float(np.sqrt(np.add.reduce(dev * dev) / values.size))


#: the window size up to which ``np.bincount`` is the faster histogram here (~3-4 k pixels)
_BINCOUNT_MAX_PX = 4096


def histogram_u8(window: NDArray[np.uint8]) -> NDArray[Any]:
    """The 256-bin histogram of an 8-bit window (a 2-D slice of a plane, or a 1-D array). A
    large one by OpenCV's ``calcHist``, which reads the slice in place where ``np.bincount``
    needs a copy of it: a near cap's window of ~30 k pixels in a third of the time. A small
    one by ``np.bincount``, whose call costs less. The same counts either way (float32 is
    exact below 2**24)."""
    if window.size <= _BINCOUNT_MAX_PX:
        return np.bincount(window.ravel(), minlength=256)
    return cv2.calcHist([window], [0], None, [256], [0, 256]).ravel()


def median_u8(window: NDArray[np.uint8], *more: NDArray[np.uint8]) -> float:
    """``np.median`` of the 8-bit values of every window together, from their histogram
    (exact; a few times faster on the arrays a blob gives, where numpy's sort and overhead
    dominate)."""
    hist = histogram_u8(window)
    for w in more:
        hist = hist + histogram_u8(w)
    return _histogram_median(hist)


def ring_median(plane: NDArray[np.uint8], box: tuple[int, int, int, int]) -> float:
    """The median of one channel over the ring around a blob's box (a pad of half its size),
    from histograms: the window's less the box's (no mask, no copy of the ring); the box's
    own mean when the ring is empty."""
    x, y, bw, bh = box
    pad = max(2, (bw + bh) // 2)
    ya, yb = max(0, y - pad), min(plane.shape[0], y + bh + pad)
    xa, xb = max(0, x - pad), min(plane.shape[1], x + bw + pad)
    in_box = plane[y : y + bh, x : x + bw]
    ring = histogram_u8(plane[ya:yb, xa:xb]) - histogram_u8(in_box)
    if not ring.any():
        return float(in_box.mean())
    return _histogram_median(ring)


def blob_features(
    *,
    area_px: int,
    width_up_px: float,
    height_up_px: float,
    fill: float,
    ey_norm: float,
    base_below_horizon_px: float | None,
    up_w: int,
    up_h: int,
    rules_pass: bool,
    sat: tuple[float, float],
    val: tuple[float, float],
    val_std: float,
    neck_ratio: float,
    at_edge: bool,
    rank: int,
    area_largest_px: int,
    below_another: bool,
    n_candidates: int,
    geometry: Geometry,
) -> list[float]:
    """One blob's row of :data:`FEATURES` (``sat`` / ``val``: its mean and the ring's median)."""
    aspect = height_up_px / max(width_up_px, 1e-6)
    if base_below_horizon_px is None:
        has_h, below, vs_exp, flat_ex = 0.0, 0.0, 0.0, 0.0
    else:
        dy = max(base_below_horizon_px, 0.0)
        has_h, below = 1.0, base_below_horizon_px / up_h
        expected = geometry.cap_width_mid_m * dy / geometry.mast_mid_m
        vs_exp = math.log(max(width_up_px, 1.0) / max(expected, 1.0))
        flat = math.sin(math.atan2(dy, geometry.focal_max_widths * up_w))
        flat_ex = aspect - flat
    return [
        math.log(max(area_px, 1)),
        math.log(max(width_up_px, 1.0)),
        min(aspect, 6.0),
        fill,
        ey_norm,
        has_h,
        below,
        vs_exp,
        min(flat_ex, 6.0),
        1.0 if rules_pass else 0.0,
        (sat[0] - sat[1]) / 255,
        (val[0] - val[1]) / 255,
        val_std / 255,
        min(neck_ratio, 3.0),
        1.0 if at_edge else 0.0,
        rank / (MAX_CANDIDATES - 1),
        area_px / max(area_largest_px, 1),
        1.0 if below_another else 0.0,
        n_candidates / MAX_CANDIDATES,
    ]
