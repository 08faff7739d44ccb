"""`swarmdock replay` on a recorded video with a per-frame truth: every frame through both
detectors and the filter, in order, and the figures against the truth."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import cv2
import pytest

from swarmdock.sim.render import Renderer
from swarmdock.tools.errors import ToolError
from swarmdock.tools.replay import (
    Truth,
    figures,
    figures_markdown,
    fused_vs_best,
    print_figures,
    print_summary,
    read_truth,
    summary,
)

from .conftest import blueprint_views, read_recording, rerun_cli, swarmdock_cli
from .test_perception import scene


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    d = tmp_path_factory.mktemp("rec")
    video, truth = d / "approach.avi", d / "truth.csv"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (640, 480))
    r = Renderer(seed=4)
    rows = []
    for i in range(30):
        # 6 empty frames (the cap out of view, behind the camera), then an approach
        world = scene([(-3.0, 0.0)] if i < 6 else [(3.0 - 0.04 * i, 0.15 - 0.004 * i)])
        out = r.render(world)
        writer.write(out.raw)
        gt = out.truths[0] if out.truths else None
        rows.append(
            {
                "frame_index": i,
                "visible": int(gt is not None),
                "ex": gt.centre_norm[0] if gt else "",
                "ey": gt.centre_norm[1] if gt else "",
                "distance_m": round(gt.distance_m, 3) if gt else "",
                "note": "rendered",  # other columns are ignored
            }
        )
    writer.release()
    with truth.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return video, truth


def test_replay_gives_every_frame_and_figures_against_the_truth(
    recording: tuple[Path, Path],
) -> None:
    video, truth = recording
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "swarmdock.tools",
            "replay",
            str(video),
            "--mounting",
            "cw90",
            "--truth",
            str(truth),
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    frames = doc["frames"]
    assert [f["frame"] for f in frames] == list(range(30))  # every frame, in order
    assert {"track_valid", "ex", "ey", "hue", "nn"} <= set(frames[0])
    assert not any(f["track_valid"] for f in frames[:6])  # nothing in view: never valid
    assert frames[-1]["track_valid"] and frames[-1]["ex"] is not None
    fig = doc["figures"]
    assert (fig["visible_frames"], fig["empty_frames"]) == (24, 6)
    assert fig["hue"]["found_visible"] >= 20 and fig["hue"]["rmse_ex"] < 0.05
    assert fig["fused"]["claimed_while_empty"] == 0
    assert fig["fused"]["rmse_ex"] < 0.08
    # the cap is within 5 m from the start of the approach
    assert fig["fused"]["acquire_within_5m_s"] == fig["fused"]["acquire_s"]
    best = fig["fused_vs_best"]
    assert best["detector"] in {"hue", "nn"} and 0 < best["frames"] <= fig["visible_frames"]
    assert fig["fused"]["acquire_s"] is not None and fig["fused"]["acquire_s"] <= 1.0
    # what needs no truth, as the frames have it
    sm = doc["summary"]
    assert sm["found"]["hue"] == sum(f["hue"] is not None for f in frames) >= 20
    assert sm["track_valid"] == sum(f["track_valid"] for f in frames)
    first = next(f["frame"] for f in frames if f["track_valid"])
    assert (sm["first_valid_frame"], sm["first_valid_s"]) == (first, first / doc["fps"])
    assert sum(sm["not_valid_because"].values()) == len(frames) - sm["track_valid"]


def test_a_bad_truth_file_is_refused_with_the_reason(tmp_path: Path) -> None:
    bad = tmp_path / "t.csv"
    bad.write_text("frame,visible\n0,1\n")
    with pytest.raises(ToolError, match="missing column"):
        read_truth(bad)
    bad.write_text("frame_index,visible,ex,ey\n0,1,left,0\n")
    with pytest.raises(ToolError, match=r"t\.csv:2"):
        read_truth(bad)
    # a visibility it cannot read is not taken as "no cap in view"
    bad.write_text("frame_index,visible,ex,ey\n0,1,0,0\n1,maybe,0,0\n")
    with pytest.raises(ToolError, match=r"t\.csv:3: visible='maybe'"):
        read_truth(bad)
    bad.write_text("frame_index,visible,ex,ey\n0,Yes,0,0\n1,no,,\n")
    assert [t.visible for t in read_truth(bad).values()] == [True, False]
    out = subprocess.run(
        [sys.executable, "-m", "swarmdock.tools", "replay", str(tmp_path / "none.avi")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 2 and "cannot open as a video" in out.stderr


def test_the_fused_track_is_held_to_the_best_detector_on_the_same_frames() -> None:
    # nn is the better detector (0.01 against 0.1); the track is scored against it only where
    # both have a position: frames 0-1, not the frame it coasts through (2) nor nn's frame 3
    per_frame = {
        "hue": {0: (0.1, 0.0), 1: (-0.1, 0.0)},
        "nn": {0: (0.01, 0.0), 1: (-0.01, 0.0), 3: (0.5, 0.0)},
        "fused": {0: (0.005, 0.0), 1: (0.005, 0.0), 2: (0.9, 0.0)},
    }
    got = fused_vs_best(per_frame)
    assert got["detector"] == "hue"  # nn's frame 3 makes its own RMSE the larger
    per_frame["nn"].pop(3)
    got = fused_vs_best(per_frame)
    assert (got["detector"], got["frames"]) == ("nn", 2)
    assert got["detector_rmse_ex"] == pytest.approx(0.01)
    assert got["fused_rmse_ex"] == pytest.approx(0.005)
    assert got["ratio"] == pytest.approx(0.5)
    assert fused_vs_best({"hue": {}, "nn": {}, "fused": {0: (0.1, 0.0)}})["detector"] is None


def test_time_to_acquire_counts_from_the_cap_in_view_and_from_it_within_5_m() -> None:
    # in view from frame 2 (at 10 m), within 5 m from frame 6; the track is valid from frame 5
    truth = {
        i: Truth(i >= 2, 0.0 if i >= 2 else float("nan"), 0.0, 12.0 - i if i < 6 else 4.0)
        for i in range(10)
    }
    frames = [
        {"frame": i, "track_valid": i >= 5, "ex": 0.0, "ey": 0.0, "hue": None, "nn": None}
        for i in range(10)
    ]
    fig = figures(frames, truth, 10.0)
    assert fig["fused"]["acquire_s"] == pytest.approx(0.3)
    assert fig["fused"]["acquire_within_5m_s"] == 0.0
    no_distance = {i: Truth(t.visible, t.ex, t.ey) for i, t in truth.items()}
    assert "acquire_within_5m_s" not in figures(frames, no_distance, 10.0)["fused"]


def test_replay_prints_its_figures_as_a_table(capsys: pytest.CaptureFixture[str]) -> None:
    truth = {i: Truth(True, 0.1, 0.0, 6.0 if i == 0 else 3.0) for i in range(4)}
    frames = [
        {
            "frame": i,
            "track_valid": i >= 1,
            "ex": 0.1,
            "ey": 0.0,
            "hue": None,
            "nn": {"ex": 0.12, "ey": 0.0},
        }
        for i in range(4)
    ]
    fig = figures(frames, truth, 10.0)
    print_figures(fig)
    out = capsys.readouterr().out
    assert "4 frames with the cap in view, 0 without" in out
    assert "RMSE ex" in out and "0.0200" in out  # nn's error, in its row
    assert "acquired 0.1 s after the cap came into view, 0.0 s after it came within 5 m" in out
    assert "against nn's 0.0200 on the 3 frames both have: 0.00x" in out
    # the recording's copy: the same rows as a markdown table
    md = figures_markdown(fig).splitlines()
    assert "| source | RMSE ex | RMSE ey | found in view | claimed, none in view |" in md
    assert any(line.startswith("| nn | 0.0200 |") for line in md), md
    assert md[-1] == "fused RMSE ex 0.0000 against nn's 0.0200 on the 3 frames both have: 0.00x"


def test_replay_writes_a_rerun_recording_that_rerun_reads_back(
    recording: tuple[Path, Path], tmp_path: Path
) -> None:
    """Issue 12's recording of a replay: every frame upright with both detectors' boxes, the
    fused track and the truth, and their offsets over time (read back by rerun's own CLI)."""
    video, truth = recording
    rrd = tmp_path / "replays" / "approach.rrd"  # its folder is made for it
    out = swarmdock_cli(
        *("replay", str(video), "--mounting", "cw90", "--truth", str(truth)),
        *("--rrd", str(rrd), "--json"),
        timeout_s=120,
    )
    assert out.returncode == 0, out.stderr
    assert (
        json.loads(out.stdout)["recording"] == str(rrd) and f"wrote {rrd} (30 frames" in out.stderr
    )
    printed = read_recording(
        rrd,
        (
            "- /camera/image -",
            "/camera/image/hue",
            "/camera/image/nn",
            "/camera/image/track",
            "/camera/image/truth",
            "/image_coords/track/ex",
            "/image_coords/truth/ex",
            "/replay/figures",  # the figures against the truth, as printed
        ),
        flag="-vv",
    )
    assert "index_name: frame" in printed and "index_name: media_time" in printed
    # it opens laid out: the video, ex and ey over the frames, the figures
    layout = rerun_cli("rrd", "print", "--verbose", str(rrd)).stdout
    assert "/viewport@ViewportBlueprint:root_container" in layout
    views = blueprint_views(layout)
    assert len(views) == 4, views


def test_the_fusion_alone_on_a_replays_detections_gives_the_replay(
    recording: tuple[Path, Path],
) -> None:
    from swarmdock.schemas.messages import Mounting
    from swarmdock.tools.replay import refuse, replay

    video, _truth = recording
    detections: list = []
    frames, fps, counts = replay(
        video, mounting=Mounting.CW90, progress=False, detections=detections
    )
    assert len(detections) == len(frames) == 30
    again, again_counts = refuse(detections, fps)
    # less whether the network's detection persisted: a fact of the detector, not given to it
    assert all(f.pop("nn_persisted") is False for f in frames)
    assert again == frames and again_counts == counts


def test_bench_fusion_smooths_a_jittered_detector_and_says_what_is_missing(
    recording: tuple[Path, Path], tmp_path: Path
) -> None:
    from swarmdock.schemas.messages import Mounting
    from swarmdock.tools.bench import fusion as bench_fusion

    video, _truth = recording
    # three draws: on this 24-frame approach one draw can go either way (stop 46: at 0.03,
    # with the 384 px network's detections, seed 1 gave 0.893 against 0.892); their median at
    # 0.05 (~16 px) shows what the scatter does, as the README's seven videos do at 0.01-0.02
    result = bench_fusion.run(
        [video.parent], jitters=[0.0, 0.05], seeds=[1, 2, 3], mounting=Mounting.CW90,
        progress=False,
    )  # fmt: skip
    clean, jittered = result["videos"][0]["rows"]
    # as rendered the detectors scatter below the reference: the same track either way
    assert clean["ratio"] is not None and clean["ratio"] == clean["ratio_without_scatter"]
    # jittered, the measured scatter weighs them down and the track smooths what it followed
    assert jittered["ratio"] < jittered["ratio_without_scatter"]
    assert [s["jitter"] for s in result["summary"]] == [0.0, 0.05]
    # a directory that is no recording: exit 2, naming what it lacks
    out = swarmdock_cli("bench", "fusion", str(tmp_path))
    assert out.returncode == 2 and "approach.avi" in out.stderr


def test_a_cap_the_verifier_doubts_gets_a_track_when_it_persists(tmp_path: Path) -> None:
    """The harbour camera's video 8 (seed 8): a white band over a dark body, a cap neither
    training renderer draws. Its first stage finds it, a verifier doubts it in most frames
    and accepts it in a few: frame by frame the track never confirms; with the nn's
    persistence (the default: doubted frames that go on a run the verifier vouched for) it
    does, on the cap, and still never while no cap is in view. The verifier is the shipped
    pair at a stricter threshold (0.75 for its 0.55): since stop 54 the pair, fine-tuned behind
    the new detector, accepts this cap frame by frame at its own, so it no longer makes the
    case (at 0.7-0.8 it does again)."""
    import onnx

    from swarmdock.schemas import messages as m
    from swarmdock.services.nn.params import SHIPPED_VERIFIER
    from swarmdock.tools import dataset
    from swarmdock.tools.replay import fusion_settings, read_imu, replay

    strict = onnx.load(str(SHIPPED_VERIFIER))
    (entry,) = [p for p in strict.metadata_props if p.key == "score_threshold"]
    entry.value = "0.75"
    onnx.save(strict, str(tmp_path / "strict_verify.onnx"))

    video, truth_csv = dataset.write_lake_video(
        tmp_path / "h8", 60, 8, progress=False, source="harbour"
    )
    truth = read_truth(truth_csv)
    # as a vehicle replays it: with its IMU log and calibration (the aPad turns fast at the end)
    imu, fusion = (
        read_imu(tmp_path / "h8" / "imu.csv"),
        fusion_settings(tmp_path / "h8" / "vehicle.toml"),
    )
    runs = {
        k: replay(
            video,
            mounting=m.Mounting.UPRIGHT,
            progress=False,
            persist_frames=k,
            imu=imu,
            fusion=fusion,
            verifier=tmp_path / "strict_verify.onnx",
        )[0]
        for k in (0, 3)
    }
    assert not any(f["nn_persisted"] for f in runs[0])
    assert not any(f["track_valid"] for f in runs[0])  # frame by frame: never a track
    persisted = [f for f in runs[3] if f["nn_persisted"]]
    assert len(persisted) >= 5
    for f in persisted:  # each one on the cap
        t = truth[f["frame"]]
        assert t.visible and abs(f["nn"]["ex"] - t.ex) < 0.1, (f["frame"], f["nn"], t)
    valid = [f for f in runs[3] if f["track_valid"]]
    assert valid and all(truth[f["frame"]].visible for f in valid)
    assert figures(runs[3], truth, 10.0, fusion=fusion)["fused"]["acquire_s"] is not None
    bad = swarmdock_cli("replay", str(video), "--persist-frames", "1")
    assert bad.returncode == 2 and "--persist-frames 1: 1 frame is no persistence" in bad.stderr


def test_replay_runs_the_hue_detector_a_vehicle_file_sets(
    recording: tuple[Path, Path], tmp_path: Path
) -> None:
    """``--config``'s ``[services.hue.params]`` (what ``calibrate-hue`` writes) is the hue
    detector the replay runs: a smallest blob larger than any cap finds nothing; a bad value
    is said."""
    video, truth = recording
    config = tmp_path / "vehicle.toml"
    config.write_text("[services.hue.params]\nmin_area_px = 100000\n")
    r = swarmdock_cli(
        "replay", str(video), "--mounting", "cw90", "--truth", str(truth), "--config",
        str(config), "--json", timeout_s=120,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["figures"]["hue"]["found_visible"] == 0
    assert doc["figures"]["nn"]["found_visible"] >= 20  # the network is not the hue's to set
    config.write_text("[services.hue.params]\nselection = 'guess'\n")
    bad = swarmdock_cli("replay", str(video), "--mounting", "cw90", "--config", str(config))
    assert bad.returncode == 2 and "params.selection" in bad.stderr, bad.stderr


def test_a_replay_without_a_truth_says_what_each_part_found(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """Per detector the frames it found something in, the two together and how far apart,
    the track's first and longest valid run, and why it was not valid with its counts as N."""

    def frame(i: int, valid: bool, reason: str, hue: bool, nn: bool) -> dict[str, Any]:
        return {
            "frame": i,
            "track_valid": valid,
            "track_reason": reason,
            "hue": {"ex": 0.10, "ey": 0.0} if hue else None,
            "nn": {"ex": 0.13, "ey": 0.04} if nn else None,
        }

    frames = [
        frame(0, False, "no target", False, False),
        frame(1, False, "1/6 detections in a row", True, False),
        frame(2, False, "2/6 detections in a row", True, True),
        frame(3, True, "", True, True),
        frame(4, True, "", False, True),
        frame(5, False, "no detection for 11 cycles", False, False),
        frame(6, True, "", True, True),
    ]
    sm = summary(frames, 10.0)
    assert sm["found"] == {"hue": 4, "nn": 4} and sm["found_by_both"] == 3
    assert sm["apart_median_norm"] == 0.05
    assert (sm["track_valid"], sm["first_valid_frame"], sm["first_valid_s"]) == (3, 3, 0.3)
    assert sm["longest_valid_run"] == 2
    assert sm["not_valid_because"] == {
        "N/N detections in a row": 2,
        "no target": 1,
        "no detection for N cycles": 1,
    }
    print_summary(sm)
    out = capsys.readouterr().out
    assert "first at frame 3, 0.3 s" in out and "not valid: N/N detections in a row" in out
