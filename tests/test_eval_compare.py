"""eval-detector's per-frame outcomes and intervals, and eval-compare's paired test, on real
runs of the hue detector over rendered frames."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from swarmdock.tools import dataset
from swarmdock.tools.errors import ToolError
from swarmdock.tools.eval_compare import compare_outcomes, verdict
from swarmdock.tools.evaluate import FrameResult, ap_matches, coco_map
from swarmdock.tools.stats import (
    ap_interval,
    ap_runs_difference,
    average_precision,
    mcnemar,
    paired_ap_difference,
    rate_runs_difference,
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
    # several runs a side (here each run twice: the seeds agree, so the frames decide)
    many = _cli(
        "eval-compare", "--a", str(runs["default"]), "--a", str(runs["default"]),
        "--b", str(runs["strict"]), "--b", str(runs["strict"]), "--json",
    )  # fmt: skip
    assert many.returncode == 0, many.stderr
    (mrow,) = json.loads(many.stdout)["sets"]
    mcaps = mrow["caps_found"]
    assert mcaps["a_runs"] == [a["correct_nonempty"]] * 2
    assert mcaps["b_runs"] == [b["correct_nonempty"]] * 2
    assert mcaps["difference"] == b["correct_nonempty"] - a["correct_nonempty"]
    low, high = mcaps["difference_95ci"]
    assert low <= mcaps["difference"] <= high and mcaps["difference"] < 0
    one = _cli("eval-compare", "--a", str(runs["default"]), "--b", str(runs["strict"]), "--json")
    (orow,) = json.loads(one.stdout)["sets"]
    assert orow["map50"]["difference_95ci"] == m["interval"]["difference_95ci"]
    shown = _cli("eval-compare", "--a", str(runs["default"]), "--b", str(runs["strict"]))
    assert (
        shown.returncode == 0
        and "A's runs" in shown.stdout
        and "over frames and runs" in (shown.stdout)
    )
    for bad in (
        ["--a", str(runs["default"])],
        [str(runs["default"]), "--a", str(runs["default"]), "--b", str(runs["strict"])],
        [str(runs["default"])],
    ):
        out = _cli("eval-compare", *bad)
        assert out.returncode == 2 and "eval-compare: error" in out.stderr, (bad, out.stderr)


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


def test_several_runs_a_side_count_the_seeds_spread() -> None:
    """B's mean less A's over frames and runs: identical runs differ by nothing, a sweeping
    change is beyond chance, and a side whose runs disagree widens the interval. One run a side
    is the paired bootstrap of the frames, draw for draw."""
    rng = np.random.default_rng(5)
    base = rng.random(120) < 0.6
    near = base ^ (rng.random(120) < 0.05)  # another seed: a few frames the other way
    far = base ^ (rng.random(120) < 0.4)
    same = rate_runs_difference([base, base], [base, base])
    assert (same.difference, same.low, same.high, same.beyond_chance) == (0.0, 0.0, 0.0, False)
    none = [False] * 40
    sweep = rate_runs_difference([none, none], [[True] * 40, [True] * 30 + [False] * 10])
    assert sweep.beyond_chance and sweep.low > 0.5
    assert sweep.b_runs == (1.0, 0.75) and sweep.b == pytest.approx(0.875)
    steady = rate_runs_difference([base, base], [near, near])
    spread = rate_runs_difference([base, base], [near, far])
    assert spread.high - spread.low > steady.high - steady.low
    with pytest.raises(ValueError, match="same frames"):
        rate_runs_difference([base], [base[:-1]])
    frames_a = [(1, [(0.9, 1), (0.4, 0)]), (0, [(0.8, 0)]), (2, [(0.7, 1)]), (1, [])] * 6
    frames_b = [(1, [(0.9, 1)]), (0, []), (2, [(0.7, 1), (0.6, 1)]), (1, [(0.3, 1)])] * 6
    one = ap_runs_difference([frames_a], [frames_b])
    classic = paired_ap_difference(frames_a, frames_b)
    assert (one.a, one.b) == (classic.a, classic.b)
    assert (one.low, one.high) == (classic.low, classic.high)
