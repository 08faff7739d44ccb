"""The hue detector's learned blob selection (``selection = "learned"``) and the tool that
trains it, ``swarmdock train-hue-scorer``, on frames our renderers draw."""

from __future__ import annotations

import itertools
import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

from swarmdock.schemas import messages as m
from swarmdock.services.hue.detector import HueDetector
from swarmdock.services.hue.params import HueParams
from swarmdock.services.hue.scorer import (
    FEATURES,
    SHIPPED_SCORER,
    BlobScorer,
    ScorerError,
    ScorerFile,
    mean_std_u8,
    mean_u8,
    median_u8,
    ring_median,
)
from swarmdock.tools import dataset
from swarmdock.tools.evaluate import FrameResult, frame_metrics

from .conftest import heavy, swarmdock_cli

LEARNED = HueParams(selection="learned")
RULES = HueParams(selection="rules")


@pytest.fixture(scope="module")
def lake_set(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """80 fresh frames of the lake camera: red and orange distractors beside the caps (seed
    apart from the shipped scorer's training sets and the README's evaluation sets)."""
    root = tmp_path_factory.mktemp("lake")
    assert dataset.entry(["--source", "lake", "--out", str(root), "--count", "80", "--seed",
                          "626262", "--quiet"]) == 0  # fmt: skip
    return root


def figures(params: HueParams, root: Path) -> dict[str, float]:
    import cv2

    det = HueDetector(params)
    results = []
    for s in dataset.read(root):
        d = det.detect(cv2.imread(str(s.image_path)), m.Mounting.UPRIGHT)
        results.append(FrameResult(s, [] if d is None else [(*d.box_raw_px, d.score)]))
    return frame_metrics(results, decision_threshold=0.0, bands=False)


@pytest.mark.parametrize("side_px", [1, 7, 40, 63, 65, 180])
def test_the_blob_statistics_are_numpys_bit_for_bit(side_px: int) -> None:
    """The features' medians, mean and spread are numpy's exact values (the shipped scorer was
    trained on them), for windows on either side of the histogram's switch from
    ``np.bincount`` to OpenCV's ``calcHist`` (4096 pixels), on views of a larger plane."""
    rng = np.random.default_rng(side_px)
    plane = rng.integers(0, 256, (400, 420), np.uint8)
    plane[::3] //= 4  # not uniform: the medians fall between values too
    win = plane[11 : 11 + side_px, 17 : 17 + side_px + 1]  # a view, not contiguous
    other = plane[300 : 300 + side_px, 5:9]
    assert median_u8(win) == float(np.median(win))
    assert median_u8(win, other) == float(np.median(np.concatenate([win.ravel(), other.ravel()])))
    mean, std = mean_std_u8(win.ravel())
    assert (mean, std) == (float(win.mean()), float(win.std()))
    assert mean_u8(win.ravel()) == float(win.mean())
    x, y, bw, bh = 60, 70, side_px, max(1, side_px // 2)
    pad = max(2, (bw + bh) // 2)
    around = np.ones(plane.shape, bool)
    around[: max(0, y - pad)] = around[y + bh + pad :] = False
    around[:, : max(0, x - pad)] = around[:, x + bw + pad :] = False
    around[y : y + bh, x : x + bw] = False
    assert ring_median(plane, (x, y, bw, bh)) == float(np.median(plane[around]))


def test_the_shipped_scorer_loads_and_scores_probabilities() -> None:
    scorer = BlobScorer.load(SHIPPED_SCORER)
    assert tuple(scorer.spec.features) == FEATURES and 0 < scorer.threshold < 1
    rows = np.zeros((3, len(FEATURES)))
    rows[1, FEATURES.index("rules_pass")] = 1.0
    p = scorer.probability(rows)
    assert p.shape == (3,) and np.all((p > 0) & (p < 1))


@pytest.mark.parametrize(("hidden", "subset"), [(True, False), (False, False), (True, True)])
def test_the_ensemble_folded_into_one_network_scores_what_its_members_do(
    hidden: bool, subset: bool
) -> None:
    """The detector runs the members as one network (standardisation folded in, the first
    layers side by side); the file's members, one by one, give the same probabilities. A
    scorer that reads only some features (``--without``) gives the same whatever the others
    hold."""
    rng = np.random.default_rng(4 if subset else 3)  # weights that give both answers
    features = [f for f in FEATURES if not subset or f not in ("rules_pass", "flat_excess")]
    n = len(features)

    def net() -> dict[str, object]:
        dims = [n, 6, 1] if hidden else [n, 1]
        layers = [
            {"weight": rng.normal(0, 1, (o, i)).tolist(), "bias": rng.normal(0, 1, o).tolist()}
            for i, o in itertools.pairwise(dims)
        ]
        return {
            "mean": rng.normal(0, 1, n).tolist(),
            "scale": rng.uniform(0.5, 2, n).tolist(),
            "layers": layers,
        }

    spec = ScorerFile.model_validate(
        {
            "format": "swarmdock-hue-scorer/1",
            "features": features,
            "networks": [net() for _ in range(3)],
            "threshold": 0.5,
        }
    )
    scorer = BlobScorer(spec)
    x = rng.normal(0, 2, (50, len(FEATURES)))
    assert np.allclose(scorer.probability(x), scorer.members_probability(x), rtol=0, atol=1e-12)
    assert 0.05 < float(np.mean(scorer.probability(x) > 0.5)) < 0.95  # not all one answer
    other = x.copy()
    other[:, FEATURES.index("rules_pass")] += 1.0
    same = np.allclose(scorer.probability(other), scorer.probability(x), rtol=0, atol=1e-12)
    assert same == subset
    assert np.allclose(scorer.members_probability(other), scorer.probability(other), atol=1e-12)


def test_the_learned_selection_beats_the_rules_among_distractors(lake_set: Path) -> None:
    """On lake frames the rules' largest plausible blob is often a red float, and they fire on
    over a quarter of the empty frames; the scorer fires on far fewer, and its success less
    false alarms (the rule it was trained for) is clearly higher. On these 80 frames: 62.9 %
    found at 28.6 % false alarms, against 57.1 % at 8.6 %."""
    rules, learned = figures(RULES, lake_set), figures(LEARNED, lake_set)

    def objective(f: dict[str, float]) -> float:
        return f["success_rate"] - f["false_positive_rate"]

    assert learned["false_positive_rate"] <= rules["false_positive_rate"] / 2, (rules, learned)
    assert objective(learned) >= objective(rules) + 0.1, (rules, learned)


def test_the_learned_selection_is_the_default_and_ir_ignores_it() -> None:
    assert HueParams().selection == "learned"
    frame = np.zeros((480, 640), np.uint8)
    frame[300:320, 300:320] = 250
    found = HueDetector(LEARNED).detect_ir(frame, m.Mounting.UPRIGHT)
    assert found is not None and found.score == pytest.approx(1.0)  # the rules' fill score


@pytest.mark.parametrize(
    ("content", "said"),
    [
        ("not json", "not JSON"),
        ('{"format": "swarmdock-hue-scorer/1"}', "not a hue scorer: features"),
        (
            json.dumps(
                {
                    "format": "swarmdock-hue-scorer/1",
                    "features": ["a", "b"],
                    "networks": [
                        {
                            "mean": [0, 0],
                            "scale": [1, 1],
                            "layers": [{"weight": [[1, 1]], "bias": [0]}],
                        }
                    ],
                    "threshold": 0.5,
                }
            ),
            "made for the features ['a', 'b']",
        ),
        (
            json.dumps(
                {
                    "format": "swarmdock-hue-scorer/1",
                    "features": list(FEATURES),
                    "networks": [
                        {
                            "mean": [0.0],
                            "scale": [1.0],
                            "layers": [{"weight": [[1.0]], "bias": [0]}],
                        }
                    ],
                    "threshold": 0.5,
                }
            ),
            "mean and scale need",
        ),
    ],
)
def test_a_bad_scorer_file_is_refused_naming_the_file_when_the_detector_starts(
    tmp_path: Path, content: str, said: str
) -> None:
    path = tmp_path / "scorer.json"
    path.write_text(content)
    with pytest.raises(ScorerError) as err:
        BlobScorer.load(path)
    assert str(path) in str(err.value) and said in str(err.value)
    # as a setting: refused where settings are checked, with the same words
    with pytest.raises(ValidationError) as bad:
        HueParams(selection="learned", scorer_path=str(path))
    assert str(path) in str(bad.value) and said in str(bad.value)
    HueParams(selection="rules", scorer_path=str(path))  # not read when not used
    with pytest.raises(ScorerError, match="cannot read the hue scorer"):
        BlobScorer.load(tmp_path / "missing.json")


def test_the_hue_service_refuses_a_scorer_it_cannot_read_in_one_line(tmp_path: Path) -> None:
    r = swarmdock_cli("hue", "--set", f"params.scorer_path={tmp_path / 'none.json'}")
    assert r.returncode == 2, r.stderr
    assert "invalid HueSettings: params" in r.stderr and "cannot read the hue scorer" in r.stderr
    assert "Traceback" not in r.stderr


def train_scorer(lake_set: Path, out: Path, *args: str) -> subprocess.CompletedProcess[str]:
    """``swarmdock train-hue-scorer`` on the lake frames, small and quiet."""
    return swarmdock_cli(
        "train-hue-scorer", "--dataset", str(lake_set), "--out", str(out), "--quiet", *args
    )


@heavy  # torch training on rendered frames
def test_train_hue_scorer_writes_a_scorer_the_detector_runs(lake_set: Path, tmp_path: Path) -> None:
    out = tmp_path / "scorer.json"
    small = ("--members", "2", "--epochs", "300", "--hidden", "8", "--seed", "4")
    r = train_scorer(lake_set, out, *small, "--json")
    assert r.returncode == 0, r.stderr
    result = json.loads(r.stdout)
    (row,) = result["sets"]
    assert row["training"]["frames"] == 56 and row["held_out"]["frames"] == 24
    assert result["rows_on_caps"] > 10 and result["rows"] > result["rows_on_caps"]
    written = json.loads(out.read_text())
    assert len(written["networks"]) == 2 and written["threshold"] == result["threshold"]
    assert written["meta"]["datasets"] == [str(lake_set)]
    # the detector runs it, and on its own training frames it beats the rules
    fitted = figures(HueParams(selection="learned", scorer_path=str(out)), lake_set)
    rules = figures(RULES, lake_set)
    assert fitted["success_rate"] - fitted["false_positive_rate"] > (
        rules["success_rate"] - rules["false_positive_rate"]
    )
    # the same frames and seed give the same file
    again = tmp_path / "again.json"
    r2 = train_scorer(lake_set, again, *small)
    assert r2.returncode == 0, r2.stderr
    assert json.loads(again.read_text())["networks"] == written["networks"]


@heavy  # torch training on rendered frames
def test_a_scorer_trained_without_a_feature_never_reads_it(lake_set: Path, tmp_path: Path) -> None:
    out = tmp_path / "scorer.json"
    r = train_scorer(
        lake_set, out, "--members", "1", "--epochs", "200", "--hidden", "4",
        "--without", "rules_pass", "--json",
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    written = json.loads(out.read_text())
    assert "rules_pass" not in written["features"] and len(written["features"]) == len(FEATURES) - 1
    assert written["meta"]["without"] == ["rules_pass"]
    scorer = BlobScorer.load(out)
    rows = np.random.default_rng(0).normal(0, 1, (20, len(FEATURES)))
    flipped = rows.copy()
    flipped[:, FEATURES.index("rules_pass")] = 1 - flipped[:, FEATURES.index("rules_pass")]
    assert np.array_equal(scorer.probability(rows), scorer.probability(flipped))
    assert figures(HueParams(selection="learned", scorer_path=str(out)), lake_set)["frames"] > 0


@pytest.mark.parametrize(
    ("args", "said"),
    [
        (["--dataset", "/nonexistent/set"], "/nonexistent/set"),
        (["--members", "0"], "--members and --threads >= 1"),
        (["--holdout", "1"], "0 < --holdout < 1"),
        (["--set", "sat_min=lots"], "--set sat_min:"),
        (["--out", "/proc/no/scorer.json"], "--out /proc/no: cannot create it"),
        (["--without", "hue_mean"], "--without hue_mean: not a feature; they are log_area_px"),
    ],
)
def test_train_hue_scorer_refuses_bad_arguments_with_exit_2(
    lake_set: Path, tmp_path: Path, args: list[str], said: str
) -> None:
    base = [] if "--dataset" in args else ["--dataset", str(lake_set)]
    r = swarmdock_cli("train-hue-scorer", *base, "--out", str(tmp_path / "s.json"), *args)
    assert r.returncode == 2 and said in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "s.json").exists()
