"""``swarmdock bench compare``: another revision's code against this tree's, in alternating pairs
of real child processes (figures printed, never asserted)."""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path

import numpy as np

from swarmdock.tools.bench.compare import SideFailed, repo_root, summary, time_side

from .conftest import swarmdock_cli

ROOT = Path(__file__).resolve().parents[1]


def test_compare_times_each_side_with_its_own_trees_code() -> None:
    """Each pair runs REV's exported files on one side and this tree's on the other: the timed
    module comes from each tree, the values are positive, the summary covers every pair."""
    head = subprocess.run(
        ["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.strip()
    got = swarmdock_cli(
        "bench",
        "compare",
        "HEAD",
        "--kernel",
        "horizon",
        "--pairs",
        "2",
        "--frames",
        "3",
        "--repeats",
        "1",
        "--json",
        timeout_s=180,
    )
    assert got.returncode == 0, got.stderr
    result = json.loads(got.stdout)
    assert result["commit"] == head and result["pairs"] == 2
    k = result["kernels"]["horizon"]
    assert k["unit"] == "us/frame" and len(k["base"]) == len(k["this"]) == len(k["ratios"]) == 2
    assert all(v > 0 and math.isfinite(v) for v in k["base"] + k["this"])
    assert k["faster_pairs"] + k["slower_pairs"] <= 2
    this_source, base_source = Path(k["source"]["this"]), Path(k["source"]["base"])
    assert this_source == ROOT / "edge" / "swarmdock" / "edge" / "horizon.py"
    assert base_source.parts[-4:] == ("edge", "swarmdock", "edge", "horizon.py")
    assert not base_source.is_relative_to(ROOT)  # REV's export, not the checkout


def test_compare_refuses_a_revision_the_repository_lacks_with_exit_2() -> None:
    got = swarmdock_cli("bench", "compare", "no-such-rev-0000", "--pairs", "1")
    assert got.returncode == 2
    assert "'no-such-rev-0000' is not a revision" in got.stderr
    bad = swarmdock_cli("bench", "compare", "HEAD", "--pairs", "0")
    assert bad.returncode == 2 and "--pairs: at least 1" in bad.stderr


def test_a_side_that_fails_names_its_tree_and_the_error(tmp_path: Path) -> None:
    frames = tmp_path / "frames.npz"
    np.savez(frames, frames=np.zeros((1, 48, 64, 3), np.uint8))
    try:
        time_side(repo_root(), "no-such-kernel", frames, 1)
    except SideFailed as exc:
        assert "kernel no-such-kernel failed" in str(exc)
        assert "unknown kernel 'no-such-kernel'" in str(exc)
    else:
        raise AssertionError("an unknown kernel ran")


def test_the_summary_is_the_median_ratio_with_wins_and_the_sign_test() -> None:
    s = summary([10.0, 10.0, 10.0, 10.0, 10.0], [8.0, 9.0, 9.5, 11.0, 7.0])
    assert s["median_ratio"] == 0.9
    assert (s["faster_pairs"], s["slower_pairs"]) == (4, 1)
    assert math.isclose(s["sign_test_p"], 0.375)  # 4 of 5, two-sided
    low, high = s["interval_95"]
    assert 0.7 <= low <= 0.9 <= high <= 1.1
    assert summary([1.0], [1.0])["interval_95"] is None  # one pair: no interval
