"""The benchmarks run and report every figure (no timing is asserted: only that they work)."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from swarmdock.tools.bench.montecarlo import Trial, summarise

from .conftest import heavy

METRICS = {
    "hue_fps",
    "nn_fps",
    "nn_fps_2cores",
    "nn_map50",
    "fusion_cycle_us",
    "frame_to_command_ms",
    "frame_to_command_ms_p99",
    "frame_to_command_ms_raw",
    "vehicle_cpu_cores_raw",
    "vehicle_cpu_cores",
    "vehicle_cpu_cores_30fps",
    "vehicle_cpu_cores_own_clock",
    "stack_cpu_cores",
    "vehicle_cpu_cores_composed",
    "vehicle_cpu_cores_onboard",
    "frame_to_command_ms_onboard",
    "frame_to_command_ms_onboard_p99",
    "vehicle_rss_mb",
    "sim_speedup",
    "capture_to_detection_ms_hue",
    "capture_to_detection_ms_nn",
}


@heavy
@pytest.mark.timeout(400)
def test_bench_all_quick_reports_every_metric_with_its_baseline(tmp_path: Path) -> None:
    try:  # inside pytest's own limit, so a hang says where it hung
        out = subprocess.run(
            [sys.executable, "-m", "swarmdock.tools", "bench", "all", "--quick", "--json"],
            capture_output=True,
            text=True,
            timeout=360,
            env={**os.environ, "TMPDIR": str(tmp_path)},
        )
    except subprocess.TimeoutExpired as exc:
        pytest.fail(f"bench all --quick still running after 360 s: {str(exc.stderr)[-2000:]}")
    assert out.returncode == 0, out.stderr[-3000:]
    # a run that went well leaves none of its stacks' logs behind
    assert not list(tmp_path.glob("swarmdock-*")), sorted(p.name for p in tmp_path.iterdir())
    doc = json.loads(out.stdout)
    assert set(doc) >= METRICS
    for name in METRICS:
        entry = doc[name]
        assert {"value", "unit", "baseline", "ratio"} <= set(entry), name
        assert math.isfinite(entry["value"]) and entry["value"] > 0, name
        assert math.isfinite(entry["baseline"]) and entry["baseline"] > 0, name
        assert entry["unit"], name
    # the vehicle's load leaves the simulator and the twin's rendering out of the whole stack's
    assert doc["stack_cpu_cores"]["baseline"] < doc["stack_cpu_cores"]["value"]
    # and it is made of each process's, named
    cores = doc["_profile"]["process_cpu_cores"]
    assert {"camera", "hue", "nn", "fusion", "docking", "sim"} <= set(cores)
    assert all(v > 0 for v in cores.values())
    # on board, frame -> command also by the vehicle's own stamps (frame header to command)
    stamped = doc["_profile"]["onboard_stamped_ms"]
    assert stamped["n"] > 0 and 0 < stamped["p50"] <= stamped["p99"], stamped
    assert stamped["p50"] == pytest.approx(doc["frame_to_command_ms_onboard"]["value"], abs=1e-3)
    assert doc["_profile"]["onboard_observer_ms"]["n"] > 0
    assert "hue detection -> track" in doc["_profile"]["hops_onboard_ms"]
    # each latency row with its runs' spread (one run each in a quick bench)
    for name in ("frame_to_command_ms", "frame_to_command_ms_onboard"):
        row = doc[name]
        assert row["runs"] == len(row["run_values"]) == 1 and row["samples"] > 0, row
        assert row["spread"]["min"] <= row["spread"]["median"] <= row["spread"]["max"], row
    # each piece of the path hot, and once more as a stage at 10 frames/s does it: woken
    kernels, cold = doc["_profile"]["kernels_us"], doc["_profile"]["kernels_cold_us"]
    assert set(cold) == set(kernels) and all(v > 0 for v in cold.values()), cold
    busy = doc["_profile"]["kernels_busy_us"]
    assert set(busy) == set(kernels) and all(v > 0 for v in busy.values()), busy
    handoff = doc["_profile"]["handoff_us"]
    assert handoff["one CPU"].keys() == {"hot", "after 100 ms asleep"}, handoff
    assert all(v > 0 for each in handoff.values() for v in each.values()), handoff
    # each layout's CPU says what share of the frames its detectors kept up with
    for name in (
        "vehicle_cpu_cores",
        "vehicle_cpu_cores_30fps",
        "vehicle_cpu_cores_composed",
        "vehicle_cpu_cores_onboard",
    ):
        handled = doc[name]["frames_handled"]
        assert len(handled) == doc[name]["runs"] and all(0 < f <= 1 for f in handled), name
    # issue 12's capture -> detection on a recording holds each detector's own work on it
    for name in ("capture_to_detection_ms_hue", "capture_to_detection_ms_nn"):
        assert doc[name]["samples"] > 0 and doc[name]["ratio"] >= 1.0, doc[name]
    assert doc["capture_to_track_ms"]["samples"] > 0  # and the fusion's track, from the same runs
    # each target of the issues beside its figure, and whether this run met it
    from swarmdock.tools.bench.speed import FULL_ONLY, TARGETS

    for name in TARGETS.keys() - FULL_ONLY:
        assert isinstance(doc[name]["target"]["met"], bool), name
    assert not FULL_ONLY & set(doc)  # a quick run leaves them out


def test_a_latency_metric_gives_each_runs_own_percentile_and_their_spread() -> None:
    from swarmdock.tools.bench.speed import _p50_against, run_spread

    by_run = [[1.0, 2.0, 3.0], [], [4.0, 6.0], [2.0]]
    got = run_spread(by_run, 50)
    assert got == {
        "runs": 3,
        "spread": {"median": 2.0, "min": 2.0, "max": 5.0},
        "run_values": [2.0, 5.0, 2.0],
    }
    m = _p50_against(by_run, 1.0, "note")
    assert m["value"] == 2.5 and m["samples"] == 6 and m["runs"] == 3
    assert m["spread"] == got["spread"]


def test_frame_to_command_pairs_each_frame_with_its_first_command_only() -> None:
    """Docking steps again on its own period with the last track, so several commands name one
    frame; one that reaches the measuring subscriber before its frame did must not pair the
    frame with a later repeat (that read as 34-55 ms stalls, a few a run)."""
    from swarmdock.tools.bench.speed import first_command_latencies

    frames: dict[int, float] = {}
    commands: dict[int, float] = {}
    for stage, capture_ns, t_s in [  # arrivals in order, first arrival kept (as run_stack does)
        ("frame", 1, 0.000),
        ("cmd", 1, 0.004),
        ("cmd", 1, 0.050),  # docking's periodic step, same cause
        ("cmd", 2, 0.103),  # its command first: the frame reached the subscriber late
        ("frame", 2, 0.105),
        ("cmd", 2, 0.140),  # a repeat, after the frame
        ("frame", 3, 0.200),  # no command yet when the run ends
    ]:
        (frames if stage == "frame" else commands).setdefault(capture_ns, t_s)
    lat, before = first_command_latencies(frames, commands)
    assert lat == pytest.approx([4.0]) and before == 1
    # the vehicle's own stamps (ns)
    lat_ns, before_ns = first_command_latencies(
        {1: 1_000_000, 2: 2_000_000}, {1: 4_500_000, 2: 5_000_000}, scale=1e-6
    )
    assert lat_ns == pytest.approx([3.5, 3.0]) and before_ns == 0


def test_the_fusion_benchmarks_baseline_is_the_filter_fusion_runs() -> None:
    """Bare filterpy, as fusion_cycle_us compares with it, runs fusion's own filter: its state
    stays a 4-vector that follows the measurement (before stop 59 it broadcast to 4 x 2 from
    its first update), with the F and Q fusion's filter uses for its cycle."""
    import numpy as np

    from swarmdock.services.fusion.filter import TrackingFilter
    from swarmdock.tools.bench.speed import bare_filter

    ekf, cycle = bare_filter()
    for _ in range(60):
        cycle()
    assert ekf.x.shape == (4,)
    assert np.allclose(ekf.x[:2], [0.1, -0.2], atol=1e-6)
    assert np.allclose(ekf.x[2:], 0.0, atol=1e-6)  # a target at rest
    fusion = TrackingFilter()
    F, Q = fusion._transition(round(fusion.params.cycle_s, 6))
    assert np.array_equal(ekf.F, F) and np.array_equal(ekf.Q, Q)


def test_monte_carlo_summary_bands() -> None:
    trials = [
        Trial(0, 1, "calm", 4.5, 0, "docked", 30.0, 0, ""),
        Trial(1, 2, "calm", 4.2, 1, "docked", 40.0, 1, ""),
        Trial(2, 3, "calm", 4.9, 2, "failed", 90.0, 3, "gave up"),
        Trial(3, 4, "turbulent", 12.0, 3, "docked", 100.0, 0, ""),
    ]
    s = summarise(trials)
    assert (s["trials"], s["successes"]) == (4, 3)
    calm45 = next(b for b in s["bands"] if b["condition"] == "calm" and b["min_distance_m"] == 4.0)
    assert calm45["trials"] == 3 and calm45["success_rate"] == 2 / 3
    assert calm45["median_time_to_dock_s"] == 35.0
    far = next(b for b in s["bands"] if b["condition"] == "turbulent")
    assert (far["min_distance_m"], far["max_distance_m"], far["success_rate"]) == (10.0, 15.0, 1.0)
    assert [f["index"] for f in s["failures"]] == [2]


def test_bench_memory_charges_each_import_to_its_package() -> None:
    """`swarmdock bench memory`: fresh interpreters import a service as its process does; every
    megabyte grown while importing is charged to one package (they add up to the total), the
    network's model session is measured apart, and an unknown service is refused."""
    cmd = [sys.executable, "-m", "swarmdock.tools", "bench", "memory"]
    out = subprocess.run([*cmd, "docking", "nn", "--json"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert set(doc) == {"docking", "nn"}
    for name, r in doc.items():
        charged = sum(r["imports_mb"].values())
        assert abs(charged - r["imports_total_mb"]) < 1.0, (name, charged, r["imports_total_mb"])
        assert {"swarmdock", "zenoh", "pydantic"} <= set(r["imports_mb"])
        assert r["total_mb"] >= r["interpreter_mb"] + r["imports_total_mb"]
    assert (
        "onnxruntime" in doc["nn"]["imports_mb"]
        and "onnxruntime" not in doc["docking"]["imports_mb"]
    )
    assert doc["nn"]["model_session_mb"] > 0 and doc["docking"]["model_session_mb"] == 0
    bad = subprocess.run([*cmd, "warp-drive"], capture_output=True, text=True)
    assert bad.returncode == 2 and "warp-drive" in bad.stderr


def test_each_target_says_what_it_compares_and_whether_the_run_met_it() -> None:
    from swarmdock.tools.bench.speed import FULL_ONLY, TARGETS, with_targets

    doc = with_targets(
        {
            "hue_fps": {"value": 350.0, "ratio": 1.01},
            "fusion_cycle_us": {"value": 43.0, "ratio": 2.5},
            "vehicle_rss_mb": {"value": 939.0, "ratio": 0.68},
            "frame_to_command_ms": {"value": 12.5, "ratio": 24.0},
            "nn_map50": {"value": 0.988, "ratio": None},
            "_profile": {},
        }
    )
    assert doc["hue_fps"]["target"] == {"on": "ratio", "op": ">=", "value": 0.95, "met": True}
    assert doc["fusion_cycle_us"]["target"]["met"] is False  # 2.5x the bare filter
    assert doc["vehicle_rss_mb"]["target"]["met"] is True
    assert doc["frame_to_command_ms"]["target"]["met"] is False
    assert doc["nn_map50"]["target"]["met"] is True  # on its value, not its missing ratio
    assert "target" not in doc["_profile"]
    # every one is measured (in full runs only, some)
    assert set(TARGETS) <= METRICS | {"vehicle_rss_mb_composed"} | FULL_ONLY


@heavy  # two trials' stacks, one after the other
def test_bench_docking_stops_with_one_line_when_a_service_dies_under_it(tmp_path: Path) -> None:
    """A stack that breaks (here the network, given a model file that is not there), and
    breaks again when its trial runs once more, ends the Monte Carlo with exit 1 and the
    service named, not a traceback and not a column of failed trials."""
    env = {**os.environ, "SWARMDOCK_MODEL_PATH": str(tmp_path / "missing.onnx")}
    cmd = [sys.executable, "-m", "swarmdock.tools", "bench", "docking", "--trials", "2"]
    out = subprocess.run(
        [*cmd, "--seed", "1", "--bands", "0", "--conditions", "calm", "--json"],
        capture_output=True,
        text=True,
        timeout=180,
        env=env,
    )
    assert out.returncode == 1, out.stderr[-2000:]
    assert "Traceback" not in out.stderr and out.stdout == ""
    last = out.stderr.strip().splitlines()[-1]
    # the process that died is named (a trial composes its services into one), and the
    # service's own line says why
    assert last.startswith("bench docking: ") and "exited" in last, last
    assert "[nn] model file" in out.stderr and "missing.onnx does not exist" in out.stderr
    # before it stops, the broken trial ran once more on a fresh stack (a broken service
    # breaks that one too; a fault of the machine would have passed)
    assert "; running it again on a fresh stack" in out.stderr, out.stderr[-2000:]


def test_bench_horizon_counts_every_frame_against_the_cameras_true_horizon(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """A few seeded frames of each of our cameras: every frame with its horizon in view is
    found within, above, below or missed, the JSON says so, and the same seed gives the same
    counts. The lake frames' seed shows a horizon (found within 3 %), so an estimate that never
    finds one fails here."""
    from swarmdock.tools.bench import horizon

    assert horizon.entry(["--frames", "10", "--seed", "777", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert set(result["sources"]) == {"lake", "harbour"}
    for counts in result["sources"].values():
        parts = sum(counts[k] for k in ("within", "above", "below", "missed"))
        assert counts["in_view"] == parts
        assert counts["in_view"] + counts["out_of_view"] <= 10
        assert 0 <= counts["caps_cut_by_the_roi"] <= counts["caps_in_frames_with_a_line"]
    lake = result["sources"]["lake"]
    assert lake["within"] >= 1
    again = horizon.run(["lake"], 10, 777, progress=False)["sources"]["lake"]
    assert {k: v for k, v in again.items() if not k.startswith("ms_")} == {
        k: v for k, v in lake.items() if not k.startswith("ms_")
    }
    with pytest.raises(SystemExit) as bad:
        horizon.entry(["--frames", "0"])
    assert bad.value.code == 2


@heavy
@pytest.mark.timeout(300)
def test_bench_capture_times_each_detection_from_its_frames_capture(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The real vehicle's camera, hue and network on a recording with an aMussel in every
    frame: both detectors answer frames and find the cap (so the mounting reached them), each
    detection's latency holds the detector's own work, the composed layout puts the camera,
    hue and the fusion (``--track``) in one process and the track is timed, and a file that is not a video is refused before anything starts (exit
    2, naming it). No timing is asserted."""
    from swarmdock.tools.bench import capture

    from .test_camera import write_video

    video = write_video(tmp_path / "approach.avi", 10.0)
    argv = [str(video), "--mounting", "cw90", "--warmup", "1", "--seconds", "3", "--json"]
    assert capture.entry(argv) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["video_fps"] == 10.0 and result["frames_published"] > 0
    assert set(result["detectors"]) == {"hue", "nn"}
    for fig in result["detectors"].values():
        assert fig["detections"] > 0 and fig["found"] > 0 and fig["malformed"] == 0
        lat, work = fig["capture_to_detection_ms"], fig["own_work_ms"]
        assert 0 < work["p50"] <= lat["p50"] <= fig["capture_to_arrival_ms"]["p50"]
        assert fig["target"]["met"] == (lat["p50"] <= capture.TARGET_P50_MS)
    assert result["wiring"] == "apad-real" and len(result["processes"]) == 3  # one each
    # issue 14's on-board layout: the camera and hue share a process
    # with the fusion's track timed too
    argv = [str(video), "--mounting", "cw90", "--warmup", "1", "--seconds", "2", "--composed"]
    assert capture.entry([*argv, "--detector", "hue", "--track", "--json"]) == 0
    composed = json.loads(capsys.readouterr().out)
    assert list(composed["processes"].values()) == [["camera", "hue", "fusion"]]
    assert composed["detectors"]["hue"]["found"] > 0
    track = composed["track"]
    assert track["frames"] > 0 and track["malformed"] == 0
    assert track["capture_to_track_ms"]["p50"] <= track["capture_to_arrival_ms"]["p50"]
    not_video = tmp_path / "notes.avi"
    not_video.write_text("not a video")
    with pytest.raises(SystemExit) as bad:
        capture.entry([str(not_video)])
    assert bad.value.code == 2
    assert "notes.avi: OpenCV cannot read a frame" in capsys.readouterr().err


def test_bench_capture_counts_what_is_not_a_detection_and_keeps_the_rest() -> None:
    """Another publisher on a detection key (bytes, JSON without the stamps, stamps of the
    wrong type) is left out of the figures, not fatal; a detection's stamps are read, and a
    track is not taken for a detection."""
    from swarmdock.schemas import messages as msgs
    from swarmdock.schemas.codec import encode
    from swarmdock.tools.bench.capture import sample_of, summarise, track_of

    good = encode(
        msgs.Detection(
            sender_id="apad1/hue",
            capture_ns=1_000_000,
            publish_ns=9_000_000,
            source=msgs.DetectionSource.HUE,
            frame_seq=3,
            detected=True,
            ex_norm=0.1,
            ey_norm=0.2,
            score=0.9,
            processing_s=0.002,
        )
    )
    assert sample_of(good, 10_000_000) == (1_000_000, 9_000_000, 10_000_000, 0.002, True)
    for bad in (
        b"\xff\x00",
        b"[1, 2]",
        b'{"capture_ns": 1}',
        b'{"capture_ns": "x", "publish_ns": 2}',
        b"null",
    ):
        assert sample_of(bad, 0) is None, bad
    assert track_of(good) is None and sample_of(b"", 0) is None
    fig = summarise([sample_of(good, 10_000_000)])  # type: ignore[list-item]
    assert fig["capture_to_detection_ms"]["p50"] == 8.0 and fig["found"] == 1
    assert fig["target"]["met"]
