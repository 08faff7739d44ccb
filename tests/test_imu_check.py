"""The IMU's signs checked against a recording (``swarmdock replay --imu``'s ``imu_check``): a
rendered lake approach, its real replay (both detectors, onnxruntime), and its IMU log as
written, then with one sign turned, as a board that reports the other way round would."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import pytest

from swarmdock.schemas import messages as m
from swarmdock.tools import dataset
from swarmdock.tools.imu_check import imu_check
from swarmdock.tools.replay import FusionReplay, ImuRow, fusion_settings, read_imu, replay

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


def test_the_log_as_written_explains_the_motion_and_a_turned_sign_is_named(
    approach: Approach,
) -> None:
    d, frames, fps, _ = approach
    settings = fusion_settings(d / "vehicle.toml")
    imu = read_imu(d / "imu.csv")
    ok = imu_check(frames, imu, fps, fusion=settings)
    assert ok["pairs"] >= 30 and ok["detector"] == "nn"
    assert ok["verdict"].startswith("ok"), ok
    w = ok["wander_px"]
    # the logged turn explains most of the cap's motion across the image
    assert w["as logged"] < 0.5 * w["without the IMU"]
    # each axis judged on the pairs where its sign moves the landing by a pixel or more
    assert ok["confirmed"] == {"pitch": True, "roll": True, "yaw rate": True}, ok
    assert ok["informative_pairs"]["roll"] >= 8
    pitch = imu_check(frames, _turned(imu, "pitch_rad"), fps, fusion=settings)
    assert pitch["verdict"].startswith("the IMU's pitch looks turned"), pitch
    yaw = imu_check(frames, _turned(imu, "yaw_rate_radps"), fps, fusion=settings)
    assert yaw["verdict"].startswith("the IMU's yaw rate looks turned"), yaw
    # this camera rolls a degree or so: a turned roll is named, or said to be untold, and
    # never blamed on another axis
    roll = imu_check(frames, _turned(imu, "roll_rad"), fps, fusion=settings)
    assert "roll" in roll["verdict"], roll
    assert not roll["verdict"].startswith(("the IMU's pitch", "the IMU's yaw")), roll


def test_a_log_that_does_not_cover_the_video_gives_no_verdict(
    approach: Approach,
) -> None:
    d, frames, fps, _ = approach
    late = [dataclasses.replace(r, time_s=r.time_s + 600.0) for r in read_imu(d / "imu.csv")]
    out = imu_check(frames, late, fps, fusion=fusion_settings(d / "vehicle.toml"))
    assert out["verdict"] == "too few frames" and out["pairs"] == 0


def test_the_running_fusion_checks_the_signs_too(approach: Approach) -> None:
    """The fusion service's own cycler, fed the replay's detections with the IMU as it comes
    live: its ``imu_check`` (the status' detail) agrees, and names a turned yaw rate."""
    d, _, fps, detections = approach
    settings = fusion_settings(d / "vehicle.toml")
    imu = read_imu(d / "imu.csv")
    for rows, verdict in ((imu, "ok"), (_turned(imu, "yaw_rate_radps"), "the IMU's yaw rate")):
        fuser = FusionReplay(fps, fusion=settings, imu=rows)
        for k, dets in enumerate(detections):
            fuser.frame(k, dets)
        signs = fuser.cycler.imu_signs
        assert signs is not None
        report = signs.report()
        assert report["pairs"] >= 30 and report["verdict"].startswith(verdict), report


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
