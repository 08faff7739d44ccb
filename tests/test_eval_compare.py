"""eval-detector's per-frame outcomes and intervals, and eval-compare's paired test, on real
runs of the hue detector over rendered frames."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from swarmdock.tools import dataset
from swarmdock.tools.errors import ToolError
from swarmdock.tools.eval_compare import compare_outcomes, verdict
from swarmdock.tools.evaluate import FrameResult, ap_matches, coco_map
from swarmdock.tools.stats import (
    ap_interval,
    average_precision,
    mcnemar,
    paired_ap_difference,
    wilson,
)


def test_wilson_and_mcnemar_known_values() -> None:
    low, high = wilson(30, 44)  # the foreign stills' 30 of 44 caps
    assert (round(low, 3), round(high, 3)) == (0.534, 0.800)
    assert wilson(0, 0) == (0.0, 1.0)
    assert wilson(0, 32)[0] == 0.0 and 0.10 < wilson(0, 32)[1] < 0.11  # none of 32 is not 0 %
    a = [True] * 20 + [True] * 7 + [False] * 3 + [False] * 5
    b = [True] * 20 + [False] * 7 + [True] * 3 + [False] * 5
    p = mcnemar(a, b)
    assert (p.both, p.only_a, p.only_b, p.neither, p.frames) == (20, 7, 3, 5, 35)
    assert p.p_value == pytest.approx(0.34375)  # 2 * P(X >= 7), X ~ Bin(10, 1/2)
    assert mcnemar([True, False], [True, False]).p_value == 1.0
    assert mcnemar([True] * 9, [False] * 9).p_value == pytest.approx(2 / 2**9)
    with pytest.raises(ValueError, match="same frames"):
        mcnemar([True], [True, False])


def test_average_precision_is_cocos_and_its_paired_interval() -> None:
    box, far = dataset.Box(100, 100, 120, 116), dataset.Box(300, 300, 303, 302, difficult=True)

    def frame(*dets: tuple[float, float, float, float, float], boxes=(box,)) -> FrameResult:  # type: ignore[no-untyped-def]
        return FrameResult(dataset.Sample(Path("x.jpg"), 640, 480, list(boxes)), list(dets))

    hit, near, off = (100, 100, 120, 116, 0.9), (104, 103, 124, 119, 0.6), (400, 400, 420, 410, 0.7)
    on_far = (300, 300, 303, 302, 0.95)  # on a difficult box: ignored, as COCO's crowd
    frames = [
        frame(hit, off), frame(near), frame(off), frame(), frame(hit, hit),
        frame(on_far, boxes=(box, far)), frame(off, boxes=()), frame((101, 99, 119, 117, 0.3)),
    ] * 3  # fmt: skip
    matches = [ap_matches(f) for f in frames]
    assert average_precision(matches) == pytest.approx(coco_map(frames)[0], abs=1e-9)
    assert ap_matches(frame(hit, hit)) == (1, [(0.9, 1), (0.9, 0)])  # one box, one match
    assert ap_matches(frame(on_far, boxes=(box, far))) == (1, [])
    same = paired_ap_difference(matches, matches, resamples=200)
    assert same.difference == 0.0 and (same.low, same.high) == (0.0, 0.0)
    assert not same.beyond_chance
    blind = [(n, []) for n, _ in matches]  # B finds nothing: AP 0, beyond chance
    worse = paired_ap_difference(matches, blind, resamples=200)
    assert worse.b == 0.0 and worse.high < 0 and worse.beyond_chance
    assert paired_ap_difference(matches, blind, resamples=200) == worse  # seeded
    low, high = ap_interval(matches, resamples=300)
    assert 0.0 < low < average_precision(matches) < high <= 1.0
    assert ap_interval([(1, [(0.9, 1)])] * 5) == (1.0, 1.0)  # every frame right: no doubt


def test_compare_outcomes_pairs_frames_and_refuses_other_sets() -> None:
    a = {
        "1.jpg": "correct",
        "2.jpg": "missed",
        "3.jpg": "false_positive",
        "4.jpg": "difficult_only",
    }
    b = {
        "1.jpg": "wrong_location",
        "2.jpg": "correct",
        "3.jpg": "correct_empty",
        "4.jpg": "difficult_only",
    }
    found, fired = compare_outcomes(a, b)
    assert (found.only_a, found.only_b, found.frames) == (1, 1, 2)
    assert (fired.only_a, fired.only_b, fired.frames) == (1, 0, 1)
    assert "as many" in verdict(found, what="caps found", good=True)
    assert "better: B" in verdict(fired, what="empty frames firing", good=False)
    with pytest.raises(ToolError, match="different frames"):
        compare_outcomes(a, {"1.jpg": "correct"})
    with pytest.raises(ToolError, match="labelled differently"):
        compare_outcomes({"1.jpg": "correct"}, {"1.jpg": "correct_empty"})


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "swarmdock.tools", *args], capture_output=True, text=True
    )


def test_two_real_runs_compared_frame_by_frame(tmp_path: Path) -> None:
    data = tmp_path / "set"
    dataset.write(data, 24, 515, "voc", progress=False)
    runs = {}
    # B misses the paler caps: it wants a saturation of 200
    for name, setting in (("default", "selection=learned"), ("strict", "sat_min=200")):
        out = _cli(
            "eval-detector", "--detector", "hue", "--dataset", str(data),
            "--set", setting, "--json",
        )  # fmt: skip
        assert out.returncode == 0, out.stderr
        doc = json.loads(out.stdout)
        n = doc["annotated_nonempty"]
        assert doc["success_rate_95ci"] == [round(x, 4) for x in wilson(doc["correct_nonempty"], n)]
        assert len(doc["frame_outcomes"]) == doc["frames"] == 24
        outcomes = list(doc["frame_outcomes"].values())
        assert outcomes.count("correct") == doc["correct_nonempty"]
        assert outcomes.count("false_positive") == doc["false_positive_frames"]
        matches = [doc["frame_matches"][k] for k in doc["frame_outcomes"]]
        assert average_precision(matches) == pytest.approx(doc["map50"], abs=1e-5)
        assert doc["map50_95ci"][0] <= doc["map50"] <= doc["map50_95ci"][1]
        runs[name] = tmp_path / f"{name}.json"
        runs[name].write_text(out.stdout)
    cmp = _cli("eval-compare", str(runs["default"]), str(runs["strict"]), "--json")
    assert cmp.returncode == 0, cmp.stderr
    (row,) = json.loads(cmp.stdout)["sets"]
    a, b = (json.loads(runs[k].read_text()) for k in ("default", "strict"))
    caps = row["caps_found"]
    assert (
        caps["a"]["count"] == a["correct_nonempty"] and caps["b"]["count"] == b["correct_nonempty"]
    )
    assert caps["a"]["of"] == a["annotated_nonempty"]
    paired = caps["paired"]
    assert paired["both"] + paired["only_a"] == a["correct_nonempty"]
    assert paired["only_a"] > paired["only_b"] and 0.0 < paired["p_value"] < 1.0
    assert caps["verdict"].startswith(f"A {paired['only_a'] - paired['only_b']} more caps found")
    assert row["empty_frames_firing"]["a"]["count"] == a["false_positive_frames"]
    m = row["map50"]
    assert (m["a"], m["b"]) == (a["map50"], b["map50"])
    low, high = m["interval"]["difference_95ci"]
    assert low <= m["interval"]["difference"] <= high
    table = _cli("eval-compare", str(runs["default"]), str(runs["strict"]))
    assert table.returncode == 0 and "caps found" in table.stdout and "p =" in table.stdout


def test_bad_files_are_refused_naming_what_is_wrong(tmp_path: Path) -> None:
    junk = tmp_path / "junk.json"
    junk.write_text("{not json")
    old = tmp_path / "old.json"
    old.write_text(json.dumps({"dataset": "x", "success_rate": 0.5}))  # before frame_outcomes
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"dataset": "y", "frame_outcomes": {"9.jpg": "missed"}}))
    mangled = tmp_path / "mangled.json"
    mangled.write_text(
        json.dumps(
            {
                "dataset": "x",
                "frame_outcomes": {"1.jpg": "correct"},
                "frame_matches": {"1.jpg": [1, [[0.9, 7]]]},
            }
        )
    )
    good = tmp_path / "good.json"
    good.write_text(json.dumps({"dataset": "x", "frame_outcomes": {"1.jpg": "correct"}}))
    for a, b, says in (
        (junk, good, "not JSON"),
        (old, good, "without frame_outcomes"),
        (tmp_path / "missing.json", good, "cannot read"),
        (good, other, "different frames"),
        (mangled, good, "bad frame_matches (1.jpg: a count below 0 or a match other"),
    ):
        out = _cli("eval-compare", str(a), str(b))
        assert out.returncode == 2 and says in out.stderr, (says, out.stderr)
