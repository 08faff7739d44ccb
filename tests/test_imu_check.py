"""The IMU's signs checked against a recording (``swarmdock replay --imu``'s ``imu_check``, the
fusion service's own check, which its status has live): a rendered lake approach, its real
replay (both detectors, onnxruntime), and its IMU log as written, then with one sign turned,
as a board that reports the other way round would (the fusion run again on the same
detections: :func:`~swarmdock.tools.replay.refuse`)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import pytest

from swarmdock.schemas import messages as m
from swarmdock.tools import dataset
from swarmdock.tools.replay import ImuRow, fusion_settings, read_imu, refuse, replay

Approach = tuple[Path, list[dict[str, Any]], float, list[dict[str, m.Detection]]]


@pytest.fixture(scope="module")
def approach(tmp_path_factory: pytest.TempPathFactory) -> Approach:
    d = tmp_path_factory.mktemp("imu") / "v"
    video, _ = dataset.write_lake_video(d, 60, 4, progress=False)
    detections: list[dict[str, m.Detection]] = []
    frames, fps, _ = replay(
        video,
        mounting=m.Mounting.UPRIGHT,
        progress=False,
        fusion=fusion_settings(d / "vehicle.toml"),
        imu=read_imu(d / "imu.csv"),
        detections=detections,
    )
    return d, frames, fps, detections


def _turned(rows: list[ImuRow], field: str) -> list[ImuRow]:
    return [dataclasses.replace(r, **{field: -getattr(r, field)}) for r in rows]


def imu_check(approach: Approach, imu: list[ImuRow]) -> dict[str, Any]:
    """The fusion's check of ``imu`` on the approach's detections."""
    d, _, fps, detections = approach
    counts = refuse(detections, fps, fusion=fusion_settings(d / "vehicle.toml"), imu=imu)[1]
    check: dict[str, Any] = counts["imu_check"]
    return check


def test_the_log_as_written_explains_the_motion_and_a_turned_sign_is_named(
    approach: Approach,
) -> None:
    imu = read_imu(approach[0] / "imu.csv")
    ok = imu_check(approach, imu)
    assert ok["pairs"] >= 30 and ok["detector"] == "nn"
    assert ok["verdict"].startswith("ok"), ok
    w = ok["wander_px"]
    # the logged turn explains most of the cap's motion across the image
    assert w["as logged"] < 0.5 * w["without the IMU"]
    # each axis judged on the pairs where its sign moves the landing by a pixel or more
    assert ok["confirmed"] == {"pitch": True, "roll": True, "yaw rate": True}, ok
    assert ok["informative_pairs"]["roll"] >= 8
    pitch = imu_check(approach, _turned(imu, "pitch_rad"))
    assert pitch["verdict"].startswith("the IMU's pitch looks turned"), pitch
    yaw = imu_check(approach, _turned(imu, "yaw_rate_radps"))
    assert yaw["verdict"].startswith("the IMU's yaw rate looks turned"), yaw
    # this camera rolls a degree or so: a turned roll is named, or said to be untold, and
    # never blamed on another axis
    roll = imu_check(approach, _turned(imu, "roll_rad"))
    assert "roll" in roll["verdict"], roll
    assert not roll["verdict"].startswith(("the IMU's pitch", "the IMU's yaw")), roll


def test_a_log_that_does_not_cover_the_video_gives_no_verdict(
    approach: Approach,
) -> None:
    late = [
        dataclasses.replace(r, time_s=r.time_s + 600.0) for r in read_imu(approach[0] / "imu.csv")
    ]
    out = imu_check(approach, late)
    assert out["verdict"] == "too few frames" and out["pairs"] == 0


def test_replay_warns_of_a_turned_sign_and_still_succeeds(approach: Approach) -> None:
    """``swarmdock replay --imu`` as a user runs it: the check in its JSON, the warning on
    stderr, exit 0 (the replay itself went well)."""
    import json
    import subprocess
    import sys

    d, *_ = approach
    turned = d / "imu_yaw_turned.csv"
    rows = _turned(read_imu(d / "imu.csv"), "yaw_rate_radps")
    turned.write_text(
        "time_s,roll_rad,pitch_rad,yaw_rate_radps\n"
        + "".join(f"{r.time_s},{r.roll_rad},{r.pitch_rad},{r.yaw_rate_radps}\n" for r in rows)
    )
    out = subprocess.run(
        [
            *(sys.executable, "-m", "swarmdock.tools", "replay", str(d / "approach.avi")),
            *("--mounting", "upright", "--imu", str(turned), "--config", str(d / "vehicle.toml")),
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["imu_check"]["verdict"].startswith("the IMU's yaw rate")
    assert "warning: the IMU's yaw rate looks turned" in out.stderr
