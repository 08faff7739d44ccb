"""``swarmdock calibrate-hue`` on real frames of our lake camera, run as a user runs it."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import cv2
import numpy as np
import pytest

from swarmdock.services.hue.config import HueSettings
from swarmdock.tools import dataset

HUE_SHIFT = 20  # OpenCV hue units (40 deg): red caps turn orange, out of the default band
#: the network's camera turns them less (24 deg). At 40 the verifier pair's second member,
#: which learnt round orange floats as look-alikes, scores the caps down at every threshold,
#: so on 20 held-out frames no threshold finds more of them (the model card's "The verifier
#: pair" measures it on 600 frames); since stop 54's detector and pair, at 32-56 deg the
#: defaults already find as many of the 20 held-out caps as any threshold does
NN_HUE_SHIFT = 12


def swarmdock(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "swarmdock.tools", *args],
        capture_output=True,
        text=True,
        timeout=300,
    )


def calibrate_hue(*args: str) -> subprocess.CompletedProcess[str]:
    return swarmdock("calibrate-hue", *args)


def calibrate_nn(*args: str) -> subprocess.CompletedProcess[str]:
    return swarmdock("calibrate-nn", *args)


def _orange(root: Path, shift: int) -> Path:
    """40 lake-camera frames seen through a camera whose colours turn red caps orange (every
    pixel's hue turned by ``shift``): the defaults, chosen for red, miss them."""
    assert dataset.entry(["--source", "lake", "--out", str(root), "--count", "40", "--seed",
                          "991177", "--quiet"]) == 0  # fmt: skip
    for path in sorted((root / "JPEGImages").glob("*.jpg")):
        hsv = cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2HSV)
        hsv[..., 0] = ((hsv[..., 0].astype(np.int16) + shift) % 180).astype(np.uint8)
        cv2.imwrite(str(path), cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR), [cv2.IMWRITE_JPEG_QUALITY, 95])
    return root


@pytest.fixture(scope="module")
def orange_set(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _orange(tmp_path_factory.mktemp("orange"), HUE_SHIFT)


@pytest.fixture(scope="module")
def orange_nn_set(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _orange(tmp_path_factory.mktemp("orange_nn"), NN_HUE_SHIFT)


def test_calibration_finds_the_caps_of_a_camera_the_defaults_miss_and_writes_a_vehicle_section(
    orange_set: Path, tmp_path: Path
) -> None:
    out = tmp_path / "hue.toml"
    r = calibrate_hue(
        "--dataset", str(orange_set), "--trials", "15", "--seed", "3", "--out", str(out), "--json",
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    result = json.loads(r.stdout)
    (row,) = result["sets"]
    default, calibrated = row["held_out_default"], row["held_out_calibrated"]
    # frames the search never saw: the defaults find (almost) no orange cap, the fit does
    assert row["held_out_default"]["frames"] == 20 and row["calibration_default"]["frames"] == 20
    assert calibrated["success_rate"] >= default["success_rate"] + 0.2, row
    assert result["better_on_held_out"] and result["params"]["hue_low_max"] > 12
    # the held-out frames paired: the caps the fit found and the defaults did not, and the test
    found = result["held_out_paired"]["caps_found"]
    with_cap = sum(found[k] for k in ("both", "only_a", "only_b", "neither"))
    assert found["only_a"] + found["both"] == round(default["success_rate"] * with_cap)
    assert found["only_b"] + found["both"] == round(calibrated["success_rate"] * with_cap)
    assert found["only_b"] > found["only_a"] and 0.0 < found["p_value"] < 1.0
    assert result["held_out_paired_verdict"] in ("better", "a trade", "within chance")
    assert "held-out frames, defaults -> calibrated: " in r.stderr
    # the file is a vehicle file's section the hue service reads, with the chosen values
    section = tomllib.loads(out.read_text())["services"]["hue"]
    settings = HueSettings(**section)
    assert {k: getattr(settings.params, k) for k in section["params"]} == pytest.approx(
        result["params"]
    )
    # the same frames and seed give the same parameters
    again = calibrate_hue("--dataset", str(orange_set), "--trials", "15", "--seed", "3", "--json")
    assert json.loads(again.stdout)["params"] == result["params"]


def test_paired_verdicts() -> None:
    from swarmdock.tools.calibrate import paired_verdict
    from swarmdock.tools.stats import Paired

    none = Paired(10, 0, 0, 10, 1.0)
    more = Paired(10, 0, 12, 10, 0.0005)  # b finds 12 caps more, or fires on 12 frames more
    less = Paired(10, 12, 0, 10, 0.0005)
    few = Paired(10, 1, 3, 10, 0.625)
    assert paired_verdict(more, none) == "better"  # more caps found
    assert paired_verdict(none, less) == "better"  # fewer empty frames firing
    assert paired_verdict(more, more) == "a trade"
    assert paired_verdict(less, none) == "worse" == paired_verdict(none, more)
    assert paired_verdict(few, few) == "within chance"


def test_a_held_fixed_setting_is_not_searched_and_nothing_better_writes_nothing(
    orange_set: Path, tmp_path: Path
) -> None:
    """With the red band held at the defaults' (``--set``), nothing finds the orange caps: exit
    1, said, and no file."""
    out = tmp_path / "hue.toml"
    r = calibrate_hue(
        "--dataset", str(orange_set), "--trials", "4", "--seed", "3", "--json", "--out", str(out),
        "--set", "hue_low_max=8", "--set", "hue_high_min=168", "--set", "sat_min=250",
    )  # fmt: skip
    assert r.returncode == 1, r.stderr
    result = json.loads(r.stdout)
    assert result["params"]["hue_low_max"] == 8 and result["params"]["sat_min"] == 250
    assert not result["better_on_held_out"] and not out.exists()
    assert "nothing better than the defaults on the held-out frames" in r.stderr


@pytest.mark.parametrize(
    ("args", "said"),
    [
        (["--dataset", "/nonexistent/set"], "--dataset /nonexistent/set: no such folder"),
        (["--trials", "0"], "--trials must be at least 1"),
        (["--holdout", "1"], "--holdout must be between 0 and 1"),
        (["--set", "sat_min=lots"], "--set sat_min:"),
        (["--set", "no_such_key=1"], "--set no_such_key:"),
        (
            ["--set", "scorer_path=/no/scorer.json"],
            "--set scorer_path: /no/scorer.json: cannot read",
        ),
    ],
)
def test_bad_arguments_are_refused_in_one_line_with_exit_2(
    orange_set: Path, args: list[str], said: str
) -> None:
    base = [] if "--dataset" in args else ["--dataset", str(orange_set)]
    r = calibrate_hue(*base, *args)
    assert r.returncode == 2 and said in r.stderr, r.stderr
    assert "Traceback" not in r.stderr


def test_the_networks_threshold_is_chosen_on_the_cameras_own_frames(
    orange_nn_set: Path, tmp_path: Path
) -> None:
    """The shipped network and verifier score orange caps lower than the red ones it learnt:
    on that camera's frames a lower threshold than the card's finds more of the held-out caps,
    and it is written as the nn's vehicle-file section; what a false alarm costs moves the
    choice (``--fp-weight``)."""
    from swarmdock.services.nn.config import NnSettings

    out = tmp_path / "nn.toml"
    r = calibrate_nn("--dataset", str(orange_nn_set), "--seed", "0", "--json", "--out", str(out))
    assert r.returncode == 0, r.stderr
    result = json.loads(r.stdout)
    chosen = result["params"]["score_threshold"]
    by_threshold = result["calibration_by_threshold"]
    assert chosen < result["default_threshold"]
    assert by_threshold[f"{chosen:g}"] == max(by_threshold.values())
    (row,) = result["sets"]
    assert row["held_out_calibrated"]["success_rate"] > row["held_out_default"]["success_rate"]
    section = tomllib.loads(out.read_text())["services"]["nn"]
    assert NnSettings(**section).score_threshold == chosen
    # a false alarm at the lowest threshold weighs three times as much: that threshold scores less
    costly = calibrate_nn(
        "--dataset", str(orange_nn_set), "--seed", "0", "--json", "--fp-weight", "3"
    )
    by_costly = json.loads(costly.stdout)["calibration_by_threshold"]
    assert by_costly["0.2"] < by_threshold["0.2"]
    bad = calibrate_nn("--dataset", str(orange_nn_set), "--thresholds", "0.5", "1.5")
    assert bad.returncode == 2 and "--thresholds: scores, from 0 to 1" in bad.stderr
