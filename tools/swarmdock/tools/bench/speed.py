"""``swarmdock bench all`` and ``bench render``: every speed figure, each beside a bare-library
baseline measured in the same run, so ratios stay comparable on a noisy shared machine.

Metrics (``value``, ``unit``, ``baseline``, ``ratio`` = value / baseline, plus the spread over
``runs``; a latency row pools its runs' ``samples`` and gives each run's own percentile,
``run_values``):

* ``hue_fps``: our hue detector on 640x480 frames, one core, vs a bare OpenCV pipeline of the
  paper's steps (crop, HSV, CLAHE, two inRange, largest connected component) on the same frames.
* ``nn_fps`` (one core) / ``nn_fps_2cores``: the shipped network end to end (ROI crop, resize,
  inference, decoding, NMS) vs a bare onnxruntime session on pre-resized tensors; its held-out
  mAP@0.5 is reported beside it (``nn_map50``).
* ``fusion_cycle_us``: one fusion-filter cycle with every heuristic (and replay bookkeeping) vs a
  bare filterpy predict + update of the same dimensions.
* ``frame_to_command_ms`` (p50, with p50 and p99 inside) / ``frame_to_command_ms_p99``: from a camera frame's publication to the velocity
  command it causes, every vehicle service its own process, vs a bare Zenoh ping-pong round trip
  between two processes. ``frame_to_command_ms_raw`` / ``vehicle_cpu_cores_raw``: the same
  with raw frames in Zenoh shared memory (the camera's ``encoding=raw``) against JPEG frames
  (the default: encoded by the camera, decoded by each detector), measured in the same run.
* ``vehicle_cpu_cores`` (camera at 10 frames/s) / ``vehicle_cpu_cores_30fps``: the vehicle's
  services while docking, less the simulator's process and the camera twin's rendering (which
  a real camera does not do; the camera reports its render CPU), baseline the machine's cores;
  ``stack_cpu_cores``: everything, the simulator included (what ``vehicle_cpu_cores`` was before stop 24).
  ``vehicle_cpu_cores_composed``: the same with every vehicle service in one process.
  ``vehicle_cpu_cores_own_clock`` (and ``_30fps_own_clock``, full runs only): every vehicle
  service on its own wall clock as on a real aPad, the simulator stamping the world on the
  wall clock (``world_epoch=wall``), so no service receives the swarm clock's 50 Hz ticks.
  ``vehicle_cpu_cores_onboard`` (and ``_30fps_onboard``, full runs only; with
  ``frame_to_command_ms_onboard`` and ``_p99``): the three together, as a real aPad runs best
  (the vehicle composed in two processes: the frame -> command path in one, the network
  detector and the alignment in the other, :data:`ONBOARD_APART`, each on a CPU of its own where there are two,
  the camera's thread beside the perception, :func:`onboard_cpus`; raw frames in shared
  memory; own wall clocks), timed by the vehicle's own stamps, against the JPEG layout in the
  same run.
  ``vehicle_rss_mb``: the whole stack's memory (for memory, a bare Python with the same imports
  per process).
* ``sim_speedup``: simulated seconds per wall second of the full stack with rendering (the
  default layout: separate processes, raw frames), as fast as it goes, vs the bare physics
  alone.
* ``capture_to_detection_ms_hue`` / ``_nn`` (issue 12): ``bench capture`` on a lake-camera
  approach rendered for the run: each detection's publication less its frame's capture, the
  real wiring's camera, hue and nn each its own process, against the detector's own work;
  ``capture_to_track_ms``: the same runs' fusion, each frame's first track, against hue's.

A metric with a target of issue 11, 12 or 14 (:data:`TARGETS`) carries ``target``: what is compared
(``value`` or ``ratio``), how, the bound and whether the run met it; the table prints it.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import psutil
from rich.console import Console
from rich.table import Table

from swarmdock.tools.errors import ApproachNotStarted, StackError
from swarmdock.tools.wiring import OFF_PATH

console = Console(stderr=True)

#: as on board: the services off the frame -> command path in a process of their own, so the
#: hue detection, the fusion and the docking share no interpreter lock with the network
ONBOARD_APART = {s: "perception" for s in OFF_PATH}


#: on CPU 1 with the perception: the camera's publication goes on after it has woken the hue
#: detection (its delivery to the network's process; the twin's rendering), and on the path's
#: core it took that core from the detection it had just woken (stop 44, 3 pairs of on-board
#: runs: p50 by the vehicle's stamps 3.54-3.66 ms against 3.83-3.94)
BESIDE_PERCEPTION = ("camera",)


def onboard_cpus(services: list[str]) -> dict[str, list[int]] | None:
    """As on board, where this process may run on CPUs 0 and 1: the frame -> command path's
    services on CPU 0, those off it and the camera on CPU 1 (``cpus``, each service's
    affinity); else None."""
    if not {0, 1} <= os.sched_getaffinity(0):
        return None
    return {s: [1] if s in OFF_PATH or s in BESIDE_PERCEPTION else [0] for s in services}


def _spread(samples: list[float]) -> dict[str, float]:
    return {"median": statistics.median(samples), "min": min(samples), "max": max(samples)}


def metric(
    samples: list[float],
    unit: str,
    baseline: list[float],
    *,
    higher_is_better: bool,
    note: str = "",
) -> dict[str, Any]:
    v, b = statistics.median(samples), statistics.median(baseline)
    return {
        "value": v,
        "unit": unit,
        "baseline": b,
        "ratio": v / b if b else None,
        "runs": len(samples),
        "spread": _spread(samples),
        "baseline_spread": _spread(baseline),
        "higher_is_better": higher_is_better,
        "note": note,
    }


def _frames(n: int, seed: int = 7) -> list[np.ndarray]:
    from swarmdock.tools.dataset import generate

    return [raw for raw, _b, _q in generate(n, seed, progress=False)]


def _rate(
    fn: Callable[[np.ndarray], object], frames: list[np.ndarray], repeats: int
) -> list[float]:
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for f in frames:
            fn(f)
        out.append(len(frames) / (time.perf_counter() - t0))
    return out


# --- detectors and filter ---------------------------------------------------------------------


def bench_hue(frames: list[np.ndarray], repeats: int) -> dict[str, Any]:
    from swarmdock.schemas.messages import Mounting
    from swarmdock.services.hue.detector import HueDetector

    cv2.setNumThreads(1)
    det = HueDetector()
    clahe = cv2.createCLAHE(clipLimit=2.0, tileGridSize=(8, 8))
    lo1, hi1 = np.array([0, 120, 70], np.uint8), np.array([8, 255, 255], np.uint8)
    lo2, hi2 = np.array([168, 120, 70], np.uint8), np.array([180, 255, 255], np.uint8)

    def bare(img: np.ndarray) -> object:  # the paper's steps, nothing more
        hsv = cv2.cvtColor(img[:, 160:], cv2.COLOR_BGR2HSV)
        h, s, v = cv2.split(hsv)
        hsv = cv2.merge((h, s, clahe.apply(v)))
        mask = cv2.bitwise_or(cv2.inRange(hsv, lo1, hi1), cv2.inRange(hsv, lo2, hi2))
        n, _, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
        return int(np.argmax(stats[1:, cv2.CC_STAT_AREA])) if n > 1 else None

    ours = _rate(lambda f: det.detect(f, Mounting.CW90), frames, repeats)
    base = _rate(bare, frames, repeats)
    return metric(ours, "frames/s", base, higher_is_better=True, note="640x480, one core")


def bench_nn(frames: list[np.ndarray], repeats: int, threads: int) -> dict[str, Any]:
    import onnxruntime as ort

    from swarmdock.schemas.messages import Mounting
    from swarmdock.services.nn.detector import OnnxDetector
    from swarmdock.services.nn.params import SHIPPED_MODEL, SHIPPED_VERIFIER

    det = OnnxDetector(SHIPPED_MODEL, threads=threads, verifier=SHIPPED_VERIFIER)  # the service's
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    bare = ort.InferenceSession(str(SHIPPED_MODEL), opts, providers=["CPUExecutionProvider"])
    tensors = [det.preprocess(f[:, 160:]) for f in frames]
    name = bare.get_inputs()[0].name
    ours = _rate(lambda f: det.detect(f, Mounting.CW90), frames, repeats)
    base = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for t in tensors:
            bare.run(None, {name: t})
        base.append(len(tensors) / (time.perf_counter() - t0))
    return metric(
        ours,
        "frames/s",
        base,
        higher_is_better=True,
        note=f"{threads} thread(s), {det.input_w}x{det.input_h} input, with its verifier; "
        "the bare session: the detector alone",
    )


def bench_nn_map(count: int) -> float:
    import tempfile

    from swarmdock.schemas.messages import Mounting
    from swarmdock.tools import dataset
    from swarmdock.tools.evaluate import evaluate, make_detector

    with tempfile.TemporaryDirectory() as tmp:
        dataset.write(Path(tmp), count, 424242, "voc", progress=False)  # never a training seed
        r = evaluate(
            Path(tmp),
            make_detector("nn", mounting=Mounting.CW90)[0],
            decision_threshold=0.35,
            progress=False,
        )
    return float(r["map50"])


def bare_filter() -> tuple[Any, Callable[[], None]]:
    """Bare filterpy running the filter fusion runs, fed as fusion feeds it (a 4-vector state,
    the fusion's own F and Q for its cycle, one 2-D measurement and its R made each cycle): the
    EKF and one cycle of it (predict + update). :func:`bench_fusion`'s baseline."""
    from filterpy.kalman import ExtendedKalmanFilter

    from swarmdock.services.fusion.filter import H, constant_velocity
    from swarmdock.services.fusion.params import FilterParams

    p = FilterParams()
    ekf = ExtendedKalmanFilter(4, 2)
    F, Q = constant_velocity(p.cycle_s, p.accel_noise)
    ekf.x, ekf.P, ekf.F, ekf.Q = np.zeros(4), np.eye(4), F, Q
    # the measurement's variance changes every cycle: R is made every cycle, as fusion makes it
    z, eye2, var = np.array([0.1, -0.2]), np.eye(2), 0.05

    def cycle() -> None:
        ekf.predict()
        ekf.update(z, HJacobian=lambda _x: H, Hx=lambda x: H @ x, R=eye2 * var)

    return ekf, cycle


def bench_fusion(cycles: int, repeats: int, *, blocks: int = 10) -> dict[str, Any]:
    """One fusion cycle (both sources fused, every heuristic, the replay bookkeeping) against
    :func:`bare_filter`'s predict + update. Each of ``repeats`` runs times ``cycles`` of each in
    ``blocks`` alternating blocks, so that the machine's drift (this VM's speed wanders by
    10-30 % from minute to minute) weighs on both alike.

    Before stop 59 the baseline ran ``cycles`` of its own after the fusion's, on filterpy's
    default column state: with a flat measurement its state broadcast to 4 x 2 from the first
    update on, and its R was a new identity matrix scaled each cycle (np.eye: ~1.5 us of the
    baseline's ~25 that was not filterpy's work; figures: the speed record, "Stop 59")."""
    from swarmdock.services.fusion.filter import TrackingFilter

    per_block = max(1, cycles // blocks)
    ours, base = [], []
    for _ in range(repeats):
        f = TrackingFilter()
        _ekf, bare_cycle = bare_filter()
        k, ours_s, base_s = 0, 0.0, 0.0
        for _b in range(blocks):
            t0 = time.perf_counter()
            for _ in range(per_block):
                k += 1
                t = k * 100_000_000
                f.add("hue", t - 1000, 0.1, -0.2)
                f.add("nn", t - 1000, 0.12, -0.21)
                f.step(t)
            t1 = time.perf_counter()
            for _ in range(per_block):
                bare_cycle()
            t2 = time.perf_counter()
            ours_s, base_s = ours_s + (t1 - t0), base_s + (t2 - t1)
        n = per_block * blocks
        ours.append(ours_s / n * 1e6)
        base.append(base_s / n * 1e6)
    return metric(
        ours,
        "us/cycle",
        base,
        higher_is_better=False,
        note="both sources fused, all heuristics; baseline: bare filterpy predict + update of "
        "the same filter, in alternating blocks",
    )


# --- the stack ---------------------------------------------------------------------------------

_PING = r"""
import sys, zenoh
c = zenoh.Config()
c.insert_json5("mode", '"client"'); c.insert_json5("connect/endpoints", '["%s"]')
c.insert_json5("scouting/multicast/enabled", "false")
s = zenoh.open(c)
pub = s.declare_publisher("bench/pong")
sub = s.declare_subscriber("bench/ping", lambda smp: pub.put(smp.payload))
print("ready", flush=True)
sys.stdin.read()
sub.undeclare(); pub.undeclare(); s.close()
"""


def bench_pingpong(endpoint: str, n: int) -> list[float]:
    """Round trips (ms) of 64-byte messages to a second process through the router."""
    import threading

    import zenoh

    from swarmdock.runtime.bus import open_session
    from swarmdock.runtime.settings import ZenohSettings

    child = subprocess.Popen(
        [sys.executable, "-c", _PING % endpoint],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    session = open_session(ZenohSettings(mode="client", connect=[endpoint]))
    got = threading.Event()
    sub = session.declare_subscriber("bench/pong", lambda _s: got.set())
    pub = session.declare_publisher("bench/ping", congestion_control=zenoh.CongestionControl.BLOCK)
    try:
        assert child.stdout is not None and child.stdout.readline().strip() == "ready"
        rtts = []
        payload = b"x" * 64
        for i in range(n + 20):
            got.clear()
            t0 = time.perf_counter()
            pub.put(payload)
            if not got.wait(2.0):
                continue
            if i >= 20:  # warm-up
                rtts.append((time.perf_counter() - t0) * 1e3)
        return rtts
    finally:
        sub.undeclare()  # type: ignore[no-untyped-call]
        pub.undeclare()  # type: ignore[no-untyped-call]
        session.close()  # type: ignore[no-untyped-call]
        if child.stdin:
            child.stdin.close()
        child.wait(timeout=10)


def run_stack(
    *,
    fps: float,
    duration_s: float,
    speed: float = 1.0,
    measure_latency: bool = True,
    composed: bool = False,
    encoding: str = "jpeg",
    own_clock: bool = False,
    apart: dict[str, str] | None = None,
    cpus: dict[str, list[int]] | None = None,
) -> dict[str, Any]:
    """Run the whole vehicle on an approach; return latencies (ms), CPU (cores), RSS (MB) and
    the achieved simulation speed. ``composed``: every vehicle service in one process
    (``swarmdock host``), the simulator apart, and the services in ``apart`` in the processes
    it names. ``encoding``: how the camera's frames travel
    to the detectors (raw in shared memory, or JPEG). ``own_clock``: every vehicle service
    on its own wall clock, as on a real aPad (the world stamped on the wall clock, real time
    only), so none of them receives the swarm clock's ticks. ``cpus``: services' CPU
    affinity (their ``cpus`` setting), e.g. :func:`onboard_cpus`."""
    import threading

    from swarmdock.schemas import messages as m
    from swarmdock.tools.launcher import Stack, json_assignment, on_wall_clocks, sim_wiring
    from swarmdock.tools.wiring import composed as composed_wiring

    args: dict[str, list[str]] = {
        "sim": [
            "--scenario",
            "ahead",
            "--speed",
            str(speed),
            "--set",
            'scenario_args={"distance_m": 10.0}',
            # a world state every physics step (50 Hz) when the camera reads faster than the
            # default 30 Hz world: at 30 and 30 the camera met the same world twice about every
            # third frame and skipped it, so a "30 frames/s" run handled ~20
            *(["--set", "world_rate_hz=50"] if fps > 25 else []),
        ],
        "camera": ["--set", f"frame_rate_hz={fps}", "--set", f"encoding={encoding}"],
    }
    for service, its_cpus in (cpus or {}).items():  # each service's CPU affinity
        args.setdefault(service, []).extend(["--set", json_assignment("cpus", its_cpus)])
    if own_clock and speed != 1.0:
        raise ValueError("own_clock runs in real time: speed must be 1")
    import tempfile

    logs = Path(tempfile.mkdtemp(prefix="swarmdock-bench-"))
    wiring = composed_wiring(sim_wiring(), apart=apart) if composed else sim_wiring()
    if own_clock:
        wiring, args["sim"] = on_wall_clocks(wiring, args["sim"])
    with Stack(wiring, service_args=args, log_dir=logs) as stack:
        missing = stack.wait_alive(90)
        if missing:
            raise StackError(f"not alive: {missing} (logs in {logs})")
        mission = stack.mission()
        bus = mission.bus
        lock = threading.Lock()
        hue_count = [0]
        #: per stage, when each frame (by capture time) first reached this process: the
        #: latencies (the frame to the first command it caused) and the profile
        reached: dict[str, dict[int, float]] = {
            s: {} for s in ("frame", "hue", "nn", "track", "cmd")
        }
        #: own clocks only: when each stage published each frame's message, by the vehicle's
        #: own stamps (ns): the profile without this process's delivery in it
        stamps: dict[str, dict[int, int]] = {s: {} for s in reached}

        def seen(stage: str, capture_ns: int, publish_ns: int = 0) -> None:
            if capture_ns:
                with lock:
                    reached[stage].setdefault(capture_ns, time.perf_counter())
                    if publish_ns:
                        stamps[stage].setdefault(capture_ns, int(publish_ns))

        #: each hue detection's own work in its process (s): the rest of the hop is the bus,
        #: the decode and waiting for a core
        hue_work_s: list[float] = []

        def on_hue(sample: Any) -> None:
            hue_count[0] += 1
            det = json.loads(sample.payload.to_bytes())
            seen("hue", det["capture_ns"], det["publish_ns"])
            hue_work_s.append(float(det.get("processing_s") or 0.0))

        def watch(stage: str, field: str) -> Callable[[Any], None]:
            def on(sample: Any) -> None:
                msg = json.loads(sample.payload.to_bytes())
                seen(stage, msg.get(field, 0), msg.get("publish_ns", 0))

            return on

        def on_frame(sample: Any) -> None:  # header only: the capture time, received when
            if sample.attachment is not None:
                head = json.loads(sample.attachment.to_bytes())
                seen("frame", head["capture_ns"], head["publish_ns"])

        subs = [
            bus.session.declare_subscriber(stack.keys.frame("rgb"), on_frame),
            bus.session.declare_subscriber(stack.keys.detection("hue"), on_hue),
            bus.session.declare_subscriber(stack.keys.detection("nn"), watch("nn", "capture_ns")),
            bus.session.declare_subscriber(stack.keys.track(), watch("track", "capture_ns")),
            bus.session.declare_subscriber(
                stack.keys.velocity_cmd(), watch("cmd", "cause_capture_ns")
            ),
        ]
        try:
            clock = mission.clock
            reply = mission.request(m.DockingAction.DOCK, dock_index=0, amussel_id="amussel1")
            if not reply.ok:
                raise StackError(reply.message)
            by_name = {n: psutil.Process(p.pid) for n, p in stack.procs.items()}
            procs = list(by_name.values())

            def twin_render_cpu_s() -> float:
                """The camera twin's rendering so far (CPU s): simulation, not vehicle work."""
                st = mission.bus.request(
                    stack.keys.service_status("camera"), m.ServiceStatus, timeout_s=3.0
                )
                return float(st.detail.get("sim_cpu_s", 0.0)) if st is not None else 0.0

            # pan, acquire and start the approach before measuring
            if not mission.wait_until(
                lambda _new: (
                    mission.last_state is not None
                    and mission.last_state.phase == m.DockingPhase.APPROACH
                ),
                30.0,
            ):
                phase = mission.last_state.phase.value if mission.last_state else "no state"
                raise ApproachNotStarted(
                    f"the approach never started in 30 s ({phase}; logs in {logs})", logs
                )
            render0 = twin_render_cpu_s()
            each0 = {n: sum(p.cpu_times()[:2]) for n, p in by_name.items()}
            sim0, wall0 = clock.now_ns(), time.monotonic()
            hue0 = hue_count[0]
            with lock:
                for r in reached.values():
                    r.clear()
                for st in stamps.values():
                    st.clear()
                hue_work_s.clear()
            rss: list[float] = []
            while time.monotonic() - wall0 < duration_s:
                time.sleep(0.5)
                rss.append(sum(p.memory_info().rss for p in procs) / 2**20)
            wall = time.monotonic() - wall0
            each = {n: (sum(p.cpu_times()[:2]) - each0[n]) / wall for n, p in by_name.items()}
            cpu = sum(each.values())
            simcpu = each.get("sim", 0.0)
            render = (twin_render_cpu_s() - render0) / wall
            achieved = (clock.now_ns() - sim0) * 1e-9 / wall
            # sim seconds of camera stream the whole chain really processed per wall second
            effective = (hue_count[0] - hue0) / fps / wall
            with lock:
                lat, cmd_first = first_command_latencies(reached["frame"], reached["cmd"])
                lat_stamped = (
                    first_command_latencies(stamps["frame"], stamps["cmd"], scale=1e-6)[0]
                    if own_clock
                    else []
                )
                hops = _hops(reached)
                hops_stamped = _hops(stamps, scale=1e-6) if own_clock else {}
                if hue_work_s:
                    hops["hue detection's own work"] = statistics.median(hue_work_s) * 1e3
            ping = bench_pingpong(stack.endpoint, 200) if measure_latency else []
        finally:
            for s in subs:
                s.undeclare()  # type: ignore[no-untyped-call]
            mission.close()
    # the services' logs are kept where a run failed (its error names the folder), not after
    # one that went well (every `bench all` left eight folders of logs in the temp dir)
    shutil.rmtree(logs, ignore_errors=True)
    return {
        #: each frame to the first command it caused, by this process's arrivals
        "latency_ms": lat,
        #: frames whose first command reached this process before the frame did: left out of
        #: latency_ms (this subscriber was late, not the vehicle)
        "command_first": cmd_first,
        #: own clocks only: the same by the vehicle's own stamps (the frame header's publish
        #: to the command's), without the hops to this process
        "latency_stamped_ms": lat_stamped,
        "cpu_cores": cpu,
        # the vehicle's own load: less the simulator's process and the camera twin's rendering
        # (a real camera delivers its frames; the render's CPU is a lower bound: OpenCV may use
        # other threads, so this is an upper bound of the vehicle's)
        "vehicle_cpu_cores": cpu - simcpu - render,
        "sim_cpu_cores": simcpu,
        "render_cpu_cores": render,
        "rss_mb": max(rss) if rss else 0.0,
        "speed": achieved,
        "effective_speed": min(achieved, effective),
        "ping_ms": ping,
        "processes": len(stack.procs),
        #: cores per process (the camera's includes the twin's rendering)
        "process_cpu_cores": {n: round(c, 3) for n, c in sorted(each.items())},
        "hops_ms": hops,
        #: own clocks only: the same hops by the vehicle's own publication stamps
        "hops_stamped_ms": hops_stamped,
    }


def first_command_latencies(
    frames: Mapping[int, float], commands: Mapping[int, float], *, scale: float = 1e3
) -> tuple[list[float], int]:
    """Each frame's time (ms) to the first velocity command that names it as its cause, both
    by capture time -> when seen (s, or ns with ``scale`` 1e-6); and how many frames were seen
    after their command (left out). Only the first command counts: docking steps again on its
    own period with the last track, so later commands repeat a frame's cause, and a command
    that arrived before its frame must not pair with one of those (it read as 34-55 ms stalls,
    a few a run, at the phase of docking's period)."""
    out, before = [], 0
    for capture_ns, t_cmd in commands.items():
        t_frame = frames.get(capture_ns)
        if t_frame is None:
            continue
        if t_cmd < t_frame:
            before += 1
            continue
        out.append((t_cmd - t_frame) * scale)
    return out, before


def _percentiles(values: list[float]) -> dict[str, float]:
    """p50 and p99 of ``values`` (ms) and how many, for the profile."""
    if not values:
        return {"n": 0}
    q = np.percentile(values, [50, 99])
    return {"p50": round(float(q[0]), 3), "p99": round(float(q[1]), 3), "n": len(values)}


def _hops(reached: dict[str, dict[int, Any]], scale: float = 1e3) -> dict[str, float]:
    """Median ms of each hop of the frame -> command path, over the frames that made it all the
    way (as seen by one more subscriber on the same router: each stage's arrival here; or by
    the stages' own publication stamps, ns, with ``scale`` 1e-6)."""
    hops: dict[str, list[float]] = {
        "camera -> hue detection": [],
        "camera -> nn detection": [],
        "hue detection -> track": [],
        "track -> velocity command": [],
    }
    for c, t_cmd in reached["cmd"].items():
        try:
            f, h, n, t = (reached[s][c] for s in ("frame", "hue", "nn", "track"))
        except KeyError:
            continue
        hops["camera -> hue detection"].append(h - f)
        hops["camera -> nn detection"].append(n - f)
        # the track closes on hue's detection; the network's only adds a measurement later
        hops["hue detection -> track"].append(t - h)
        hops["track -> velocity command"].append(t_cmd - t)
    return {k: statistics.median(v) * scale for k, v in hops.items() if v}


#: each piece of work on the frame -> command path, as a call on frame ``i`` of the set it
#: was made for (:func:`kernel_work`)
Kernels = dict[str, Callable[[int], object]]


def kernel_work(frames: list[np.ndarray]) -> Kernels:
    """Each piece of work on the frame -> command path on ``frames``, loaded and warmed once
    (the detectors' models), for :func:`bench_kernels` and :func:`bench_kernels_cold`."""
    from swarmdock.runtime.frames import decode_image, encode_jpeg
    from swarmdock.schemas import messages as m
    from swarmdock.schemas.codec import decode, encode
    from swarmdock.services.hue.detector import HueDetector
    from swarmdock.services.nn.detector import OnnxDetector
    from swarmdock.services.nn.params import SHIPPED_MODEL, SHIPPED_VERIFIER

    def header(encoding: m.ImageEncoding) -> m.FrameHeader:
        return m.FrameHeader(
            sender_id="apad1/camera",
            capture_ns=1,
            publish_ns=1,
            camera_id="kinect",
            seq=0,
            channel="rgb",
            encoding=encoding,
            width_px=frames[0].shape[1],
            height_px=frames[0].shape[0],
            mounting=m.Mounting.CW90,
            pan_angle_rad=0.0,
            pan_moving=False,
            dock_index=0,
        )

    jpegs = [encode_jpeg(f) for f in frames]
    raws = [f.tobytes() for f in frames]
    hj, hr = header(m.ImageEncoding.JPEG), header(m.ImageEncoding.BGR8)
    hue, nn = HueDetector(), OnnxDetector(SHIPPED_MODEL, threads=1, verifier=SHIPPED_VERIFIER)
    det = m.Detection(
        sender_id="apad1/hue",
        capture_ns=1,
        publish_ns=1,
        source=m.DetectionSource.HUE,
        frame_seq=0,
        detected=True,
        ex_norm=0.1,
        ey_norm=0.2,
        score=0.9,
        box=m.BoxNorm(x_min=0.1, y_min=0.1, x_max=0.2, y_max=0.2),
        processing_s=0.002,
    )
    wire = encode(det)
    work: dict[str, Callable[[int], object]] = {
        "JPEG encode (camera)": lambda i: encode_jpeg(frames[i]),
        "JPEG decode (each detector)": lambda i: decode_image(hj, jpegs[i]),
        "raw frame copy (camera, into shared memory)": lambda i: frames[i].tobytes(),
        "raw frame view (each detector)": lambda i: decode_image(hr, raws[i]),
        "header encode + decode (JSON, validated)": lambda i: decode(m.FrameHeader, encode(hj)),
        "hue detection": lambda i: hue.detect(frames[i], m.Mounting.CW90),
        "nn detection (1 thread)": lambda i: nn.detect(frames[i], m.Mounting.CW90),
        "detection encode + decode (JSON, validated)": lambda i: decode(m.Detection, wire),
    }
    for fn in work.values():  # loaded and warmed once, so neither figure is a first call
        fn(0)
    return work


#: a stage on the path sleeps between frames: one period of the camera at 10 frames/s
IDLE_S = 0.1


def _busy_wait(duration_s: float) -> None:
    """Spin on the clock: the thread, and its vCPU, never idle."""
    end = time.perf_counter() + duration_s
    while time.perf_counter() < end:
        pass


def bench_kernels_cold(
    work: Kernels,
    n_frames: int,
    samples: int,
    *,
    wait: Callable[[float], None] = time.sleep,
) -> dict[str, float]:
    """Median microseconds of each piece of :func:`bench_kernels` done once after
    :data:`IDLE_S` asleep, as each stage of the path does it at 10 frames/s: what the
    machine's wake-up (its caches, and on a VM the idle vCPU's) adds to the hot figure.
    On this 2-core VM a header's encode took 1.8 us hot and ~125 us after 100 ms asleep
    (stop 45): why the hops in the stack are many times the pieces they are made of.

    ``wait=_busy_wait``: the same wait spent spinning instead of asleep, so the CPU never idles. Stop 46
    here: a header's encode + decode ~12 us after 30 ms of spinning against ~220 us after
    30 ms asleep (~15 us either way after 10 ms), and a 200 Hz timer thread on the same CPU
    kept nothing warm: what the sleep costs is the CPU given up for that long (on this VM,
    to whatever else the host runs there), not the wake-up itself. After 100 ms even a
    spinning thread lost it at times (67 us once, 284 us in a `bench all` run)."""
    out = {}
    for name, fn in work.items():
        per = []
        for k in range(samples):
            wait(IDLE_S)
            t0 = time.perf_counter()
            fn(k % n_frames)
            per.append((time.perf_counter() - t0) * 1e6)
        out[name] = statistics.median(per)
    return out


def _handoff_us(cpus: tuple[int, int], samples: int, idle_s: float) -> float:
    """Median us from one thread's notify (after ``idle_s`` asleep) to the waiting thread's
    wake, the two on ``cpus`` (the notifier's, the waiter's)."""
    import threading

    cond, box, waits = threading.Condition(), [0], []

    def waiter() -> None:
        os.sched_setaffinity(threading.get_native_id(), {cpus[1]})
        with cond:
            for _ in range(samples):
                while not box[0]:
                    cond.wait()
                waits.append(time.perf_counter_ns() - box[0])
                box[0] = 0

    me, was = threading.get_native_id(), os.sched_getaffinity(0)
    t = threading.Thread(target=waiter, daemon=True)
    t.start()
    try:
        os.sched_setaffinity(me, {cpus[0]})
        for _ in range(samples):
            time.sleep(idle_s)
            with cond:
                box[0] = time.perf_counter_ns()
                cond.notify()
            while box[0]:  # taken before the next
                time.sleep(0.001)
    finally:
        os.sched_setaffinity(me, was)
        t.join(5.0)
    return statistics.median(waits) / 1e3


def bench_handoff(samples: int) -> dict[str, dict[str, float]]:
    """What one hand-off between two threads costs (us), as the path makes several a frame
    (the camera's put to Zenoh's callback thread, to the hue detection's loop, and on through
    the fusion and docking): after :data:`IDLE_S` asleep, as at 10 frames/s, on one CPU and
    (where this process may run on CPUs 0 and 1) across the two; and hot, 0.5 ms apart.
    Stop 45 here: ~89-98 us on one CPU after the sleep, ~218-252 across; 0.5 ms apart ~24-32
    and ~127 (an idle vCPU halts at once here: `haltpoll` with `guest_halt_poll_ns=0`)."""
    pairs = {"one CPU": (0, 0)}
    if {0, 1} <= os.sched_getaffinity(0):
        pairs["CPU 0 to CPU 1"] = (0, 1)
    return {
        name: {
            "hot": _handoff_us(cpus, samples, 0.0005),
            "after 100 ms asleep": _handoff_us(cpus, samples, IDLE_S),
        }
        for name, cpus in pairs.items()
    }


def bench_kernels(work: Kernels, n_frames: int, repeats: int) -> dict[str, float]:
    """Median microseconds of each piece of work on the frame -> command path, in one process,
    hot (one after another over ``n_frames``): what the hops above are made of."""
    out = {}
    for name, fn in work.items():
        per = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            for i in range(n_frames):
                fn(i)
            per.append((time.perf_counter() - t0) / n_frames * 1e6)
        out[name] = statistics.median(per)
    return out


def bare_imports_rss_mb() -> float:
    """Resident memory of a bare Python that imported what our services import."""
    code = (
        "import numpy, cv2, zenoh, onnxruntime, pydantic, filterpy, psutil; "
        "print(psutil.Process().memory_info().rss)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return int(out.stdout.strip()) / 2**20


def bare_physics_speedup(sim_s: float = 20.0) -> float:
    from swarmdock.sim import scenarios
    from swarmdock.sim.world import World

    w = World(scenarios.ahead(0))
    w.set_speed_refs(0.2, 0.0, 0.05)
    steps = int(sim_s / w.config.physics_dt_s)
    t0 = time.perf_counter()
    for _ in range(steps):
        w.step()
    return sim_s / (time.perf_counter() - t0)


def bench_render(frames: int) -> dict[str, Any]:
    from swarmdock.runtime.frames import encode_jpeg
    from swarmdock.sim import scenarios
    from swarmdock.sim.render import Renderer
    from swarmdock.sim.world import World

    cv2.setNumThreads(1)
    w = World(scenarios.demo(0))
    snap = w.snapshot(apad_id="apad1", sender_id="bench", now_ns=0)
    r = Renderer(seed=0)
    rates, jpeg_rates = [], []
    for _ in range(3):
        t0 = time.perf_counter()
        for _i in range(frames):
            r.render(snap)
        rates.append(frames / (time.perf_counter() - t0))
        t0 = time.perf_counter()
        for _i in range(frames):
            encode_jpeg(r.render(snap).raw)
        jpeg_rates.append(frames / (time.perf_counter() - t0))
    phys = [bare_physics_speedup(10.0) for _ in range(3)]
    return {
        "render_fps": metric(
            rates,
            "frames/s",
            [30.0] * 3,
            higher_is_better=True,
            note="640x480, one core; baseline: the 30 FPS target",
        ),
        "render_jpeg_fps": metric(
            jpeg_rates, "frames/s", [30.0] * 3, higher_is_better=True, note="render + JPEG encode"
        ),
        "physics_speedup": metric(
            phys, "x real time", [1.0] * 3, higher_is_better=True, note="bare physics, no rendering"
        ),
    }


def run_spread(by_run: list[list[float]], q: float) -> dict[str, Any]:
    """How far apart the runs of a latency metric are: each run's own ``q``-th percentile, and
    their median, min and max (the value itself pools every run's samples). On this 2-core
    VM one on-board run's p50 differed from the next by up to 40 % on the same code (stop
    45: 3.13-4.50 ms in 15 runs of 20 s), so a figure without its runs' spread says little."""
    per = [float(np.percentile(r, q)) for r in by_run if r]
    return {"runs": len(per), "spread": _spread(per), "run_values": [round(v, 3) for v in per]}


def _p50_against(by_run: list[list[float]], baseline_ms: float, note: str) -> dict[str, Any]:
    """A latency metric: the p50 of every run's samples (``by_run``) against another path's p50
    (same run), with the runs' spread."""
    pooled = [x for r in by_run for x in r]
    q = {k: float(np.percentile(pooled, k)) for k in (50, 99)}
    return {
        "value": q[50],
        "unit": "ms",
        "baseline": baseline_ms,
        "ratio": q[50] / baseline_ms,
        **run_spread(by_run, 50),
        "samples": len(pooled),
        "higher_is_better": False,
        "note": note,
        "p50": q[50],
        "p99": q[99],
    }


def _layout_metrics(
    out: dict[str, Any],
    runs: list[dict[str, Any]],
    *,
    latency: tuple[str, float, str] | None,
    cpu: tuple[str, list[float], str],
    stamped: bool = False,
) -> None:
    """A vehicle layout's runs as metrics: its frame-to-command p50 against the default's
    (``latency``: name, baseline p50, note; left out when no latency was measured; ``stamped``:
    by the vehicle's own stamps, on own clocks) and its CPU against the default's (``cpu``:
    name, baseline samples, note)."""
    if latency is not None:
        name, base_p50, note = latency
        by_run = [r["latency_stamped_ms" if stamped else "latency_ms"] for r in runs]
        if any(by_run):
            out[name] = _p50_against(by_run, base_p50, note)
    name, base, note = cpu
    out[name] = metric(
        [r["vehicle_cpu_cores"] for r in runs], "cores", base, higher_is_better=False, note=note
    )
    out[name]["frames_handled"] = frames_handled(runs)


def frames_handled(runs: list[dict[str, Any]]) -> list[float]:
    """Per run, the share of the camera's frames its detectors handled. A run that kept up
    with only part of them (latest-only: the rest were dropped) spends less, so its CPU
    counts only beside this share."""
    return [round(min(1.0, r["effective_speed"]), 3) for r in runs]


def run_all(quick: bool) -> dict[str, Any]:
    reps = 2 if quick else 5
    out: dict[str, Any] = {}
    console.print("[bold]bench all[/] " + ("(quick)" if quick else "(full)"))
    console.print("  rendering test frames ...")
    frames = _frames(30 if quick else 120)
    console.print("  hue detector ...")
    out["hue_fps"] = bench_hue(frames, reps)
    console.print("  network, 1 and 2 threads ...")
    out["nn_fps"] = bench_nn(frames, reps, 1)
    out["nn_fps_2cores"] = bench_nn(frames, reps, 2)
    console.print("  network held-out mAP@0.5 ...")
    map50 = bench_nn_map(60 if quick else 600)
    out["nn_map50"] = {
        "value": map50,
        "unit": "mAP@0.5",
        "baseline": 0.7064,
        "ratio": map50 / 0.7064,
        "runs": 1,
        "note": "held-out seed 424242; baseline: the paper's chosen SSD",
    }
    console.print("  the frame -> command path's pieces, one by one ...")
    few = frames[:30]
    work = kernel_work(few)  # (the models loaded once for both)
    kernels = bench_kernels(work, len(few), reps)
    console.print("  the same pieces, each after 100 ms asleep ...")
    kernels_cold = bench_kernels_cold(work, len(few), 5 if quick else 15)
    console.print("  the same pieces, each after 100 ms spinning (the CPU never idle) ...")
    kernels_busy = bench_kernels_cold(work, len(few), 3 if quick else 10, wait=_busy_wait)
    handoff = bench_handoff(5 if quick else 30)
    console.print("  fusion filter ...")
    out["fusion_cycle_us"] = bench_fusion(300 if quick else 3000, reps)
    runs = 1 if quick else 3
    lat, ping, cpu10, cpu30, rss, stack10 = [], [], [], [], [], []
    s10s, s30s = [], []
    for i in range(runs):
        console.print(f"  vehicle stack at 10 frames/s, run {i + 1}/{runs} ...")
        s10 = run_stack(fps=10.0, duration_s=5.0 if quick else 20.0)
        s10s.append(s10)
        lat += s10["latency_ms"]
        ping += s10["ping_ms"]
        cpu10.append(s10["vehicle_cpu_cores"])
        stack10.append(s10["cpu_cores"])
        rss.append(s10["rss_mb"])
        console.print(f"  vehicle stack at 30 frames/s, run {i + 1}/{runs} ...")
        s30 = run_stack(fps=30.0, duration_s=6.0 if quick else 15.0, measure_latency=False)
        cpu30.append(s30["vehicle_cpu_cores"])
        s30s.append(s30)
    if not lat:
        raise StackError("no frame-to-command latencies measured (did the approach start?)")
    p = {q: float(np.percentile(lat, q)) for q in (50, 99)}
    b = {q: float(np.percentile(ping, q)) for q in (50, 99)}
    for q, name in ((50, "frame_to_command_ms"), (99, "frame_to_command_ms_p99")):
        out[name] = {
            "value": p[q],
            "unit": "ms",
            "baseline": b[q],
            "ratio": p[q] / b[q],
            **run_spread([r["latency_ms"] for r in s10s], q),
            "samples": len(lat),
            "baseline_samples": len(ping),
            "higher_is_better": False,
            "note": f"p{q}, camera publication -> velocity command, {s10['processes']} processes; "
            "baseline: Zenoh ping-pong RTT",
            "p50": p[50],
            "p99": p[99],
        }
    cores = float(psutil.cpu_count() or 1)
    out["vehicle_cpu_cores"] = metric(
        cpu10,
        "cores",
        [cores] * len(cpu10),
        higher_is_better=False,
        note="baseline: cores on this machine",
    )
    out["vehicle_cpu_cores"]["frames_handled"] = frames_handled(s10s)
    out["stack_cpu_cores"] = metric(
        stack10,
        "cores",
        cpu10,
        higher_is_better=False,
        note="camera at 10 frames/s, with the simulator and the twin's rendering; "
        "baseline: the vehicle alone, same runs",
    )
    out["vehicle_cpu_cores_30fps"] = metric(
        cpu30,
        "cores",
        [cores] * len(cpu30),
        higher_is_better=False,
        note="baseline: cores on this machine",
    )
    out["vehicle_cpu_cores_30fps"]["frames_handled"] = frames_handled(s30s)
    nproc = s10["processes"]
    bare = bare_imports_rss_mb() * nproc
    out["vehicle_rss_mb"] = metric(
        rss,
        "MB",
        [bare] * len(rss),
        higher_is_better=False,
        note=f"{nproc} processes; baseline: {nproc} bare Pythons with the same imports",
    )
    console.print("  vehicle stack with raw frames in shared memory ...")
    jp = [
        run_stack(fps=10.0, duration_s=5.0 if quick else 20.0, encoding="raw") for _ in range(runs)
    ]
    _layout_metrics(
        out,
        jp,
        latency=(
            "frame_to_command_ms_raw",
            p[50],
            "p50 with raw frames in Zenoh shared memory (encoding=raw); "
            "baseline: JPEG frames (the default), same run",
        ),
        cpu=(
            "vehicle_cpu_cores_raw",
            cpu10,
            "camera at 10 frames/s with raw frames; baseline: JPEG frames, same run",
        ),
    )
    console.print("  vehicle stack composed in one process, 10 frames/s ...")
    comp = [
        run_stack(fps=10.0, duration_s=5.0 if quick else 20.0, composed=True) for _ in range(runs)
    ]
    _layout_metrics(
        out,
        comp,
        latency=(
            "frame_to_command_ms_composed",
            p[50],
            "p50 with every vehicle service in one process; baseline: separate processes",
        ),
        cpu=(
            "vehicle_cpu_cores_composed",
            cpu10,
            "camera at 10 frames/s, every vehicle service in one process; "
            "baseline: separate processes",
        ),
    )
    out["vehicle_rss_mb_composed"] = metric(
        [c["rss_mb"] for c in comp],
        "MB",
        rss,
        higher_is_better=False,
        note=f"{comp[0]['processes']} processes (sim + one host); baseline: separate processes",
    )
    console.print("  vehicle stack on its own wall clock (no swarm clock ticks), 10 frames/s ...")
    own = [
        run_stack(fps=10.0, duration_s=5.0 if quick else 20.0, own_clock=True) for _ in range(runs)
    ]
    _layout_metrics(
        out,
        own,
        latency=None,
        cpu=(
            "vehicle_cpu_cores_own_clock",
            cpu10,
            "camera at 10 frames/s, every vehicle service on its own wall clock as on a real "
            "aPad (the world stamped on the wall clock: no 50 Hz ticks to each service); "
            "baseline: the services on the swarm clock, same run",
        ),
    )
    if not quick:
        own30 = [
            run_stack(fps=30.0, duration_s=15.0, own_clock=True, measure_latency=False)
            for _ in range(runs)
        ]
        _layout_metrics(
            out,
            own30,
            latency=None,
            cpu=(
                "vehicle_cpu_cores_30fps_own_clock",
                cpu30,
                "camera at 30 frames/s, own wall clocks; baseline: on the swarm clock",
            ),
        )
    # the layout a real aPad runs best: composed (the frame -> command path in one process,
    # the services off it in a second), raw frames in shared memory, its own wall clocks
    # and, on two CPUs or more, the path on one CPU and the services off it on another
    from swarmdock.tools.launcher import sim_wiring

    board_cpus = onboard_cpus([s for s in sim_wiring().services if s != "sim"])
    console.print(
        "  vehicle stack as on board: composed, raw frames, own clocks"
        + (", path and perception on CPUs 0 and 1" if board_cpus else "")
        + ", 10 frames/s ..."
    )
    # more runs than the other layouts': its p50 is issue 14's tightest bound, and one run's
    # differed from the next by up to 40 % here (stop 45: their scatter ~10 %); over 6 runs
    # the figure's standard error is ~4 % of it, over 3 ~6 %
    board = [
        run_stack(
            fps=10.0,
            duration_s=5.0 if quick else 20.0,
            composed=True,
            encoding="raw",
            own_clock=True,
            apart=ONBOARD_APART,
            cpus=board_cpus,
        )
        for _ in range(1 if quick else 6)
    ]
    _layout_metrics(
        out,
        board,
        latency=(
            "frame_to_command_ms_onboard",
            p[50],
            "p50 as on board (composed: the frame -> command path in one process, nn and align "
            "in another, on CPUs 0 and 1 where there are two; raw frames, own clocks), by the "
            "vehicle's own stamps (the frame header's publish to the command's); baseline: "
            "separate processes, JPEG, swarm clock, by one more subscriber",
        ),
        stamped=True,
        cpu=(
            "vehicle_cpu_cores_onboard",
            cpu10,
            "camera at 10 frames/s as on board (composed in two processes, raw frames in "
            "shared memory, own wall clocks); baseline: separate processes, JPEG, swarm clock, "
            "same run",
        ),
    )
    board_lat = [x for r in board for x in r["latency_stamped_ms"]]
    if board_lat:  # issue 14's p99 bound, as on board
        p99 = float(np.percentile(board_lat, 99))
        out["frame_to_command_ms_onboard_p99"] = {
            **out["frame_to_command_ms_onboard"],
            "value": p99,
            "baseline": p[99],
            "ratio": p99 / p[99],
            **run_spread([r["latency_stamped_ms"] for r in board], 99),
            "note": "p99 as on board, by the vehicle's own stamps; baseline: the default "
            "layout's p99 (separate processes, JPEG, swarm clock, by one more subscriber)",
        }
    if not quick:
        board30 = [
            run_stack(
                fps=30.0,
                duration_s=15.0,
                composed=True,
                encoding="raw",
                own_clock=True,
                apart=ONBOARD_APART,
                cpus=board_cpus,
                measure_latency=False,
            )
            for _ in range(runs)
        ]
        _layout_metrics(
            out,
            board30,
            latency=None,
            cpu=(
                "vehicle_cpu_cores_30fps_onboard",
                cpu30,
                "camera at 30 frames/s as on board; baseline: separate processes, JPEG, "
                "swarm clock",
            ),
        )
    console.print("  simulation speed-up, full stack as fast as it goes ...")
    paces = (3.0, 6.0) if quick else (2.0, 4.0, 6.0, 10.0)
    speeds = []
    stalled: list[float] = []
    for _ in range(runs):
        # the fastest pace at which the chain still processes the camera stream: sim seconds
        # of frames the detectors really handled per wall second, best over a few paces; a
        # pace at which the search never confirmed the aMussel did not keep up (its count is
        # in the note), and only when none did is the run an error
        runs_at = []
        for pace in paces:
            try:
                runs_at.append(
                    run_stack(
                        fps=10.0,
                        duration_s=6.0 if quick else 12.0,
                        speed=pace,
                        measure_latency=False,
                        # the vehicle's default frames (raw, since stop 35; JPEG is the
                        # baseline of the latency and CPU rows, and cost this ~18 %: 7.3 against
                        # 8.3-9.1x at a 10x pace, stop 44)
                        encoding="raw",
                    )
                )
            except ApproachNotStarted as exc:
                # expected at a pace the chain cannot keep up with: said, its logs not kept
                stalled.append(pace)
                if exc.logs is not None:
                    shutil.rmtree(exc.logs, ignore_errors=True)
                console.print(
                    f"    at {pace:g}x the chain did not keep up: the approach never started "
                    "in 30 s"
                )
        if not runs_at:
            raise ApproachNotStarted(f"the approach never started at any pace ({paces})")
        speeds.append(max(r["effective_speed"] for r in runs_at))
    phys = [bare_physics_speedup(10.0 if quick else 30.0) for _ in range(runs)]
    out["sim_speedup"] = metric(
        speeds,
        "x real time",
        phys,
        higher_is_better=True,
        note="full stack with rendering (separate processes, raw frames) at paces "
        + "/".join(f"{p:g}x" for p in paces)
        + ", counting only the camera time the detectors processed; baseline: bare physics"
        + (f"; paces at which the approach never started: {sorted(stalled)}" if stalled else ""),
    )
    bench_capture_latency(out, quick)
    out["_profile"] = {
        "kernels_us": kernels,
        "kernels_cold_us": kernels_cold,
        "kernels_busy_us": kernels_busy,
        "handoff_us": handoff,
        "hops_ms": s10["hops_ms"],
        "hops_ms_raw": jp[-1]["hops_ms"] if jp else {},
        "process_cpu_cores": s10["process_cpu_cores"],
        "hops_onboard_ms": board[-1]["hops_stamped_ms"],
        "onboard_stamped_ms": _percentiles(board_lat),
        "onboard_observer_ms": _percentiles([x for r in board for x in r["latency_ms"]]),
        "onboard_command_first": sum(r["command_first"] for r in board),
        "note": "kernels: median us per frame in one process, one after another; "
        "kernels_cold_us: the same, each done once after 100 ms asleep (as a stage of the path "
        "at 10 frames/s); kernels_busy_us: the same after 100 ms spinning instead (the CPU "
        "never idle: what the sleep's cost is made of); handoff_us: one thread's notify to "
        "another's wake; hops: median ms between the stages' arrivals at one more subscriber on the router (JPEG frames, and raw frames); "
        "hops_onboard_ms: the last on-board run's, by the stages' own publication stamps; "
        "process_cpu_cores: each process of the 10 frames/s run (the camera's with the "
        "twin's rendering); onboard_stamped_ms: the on-board runs' frame -> command by the "
        "vehicle's own wall-clock stamps (the frame header's publish to the command's: "
        "frame_to_command_ms_onboard's samples); onboard_observer_ms: the same runs timed by "
        "one more subscriber on the router, as the other layouts are (a raw frame reaches it "
        "later than a command does, so it reads lower; onboard_command_first: frames it saw "
        "only after their command, left out)",
    }
    out["_machine"] = {
        "cpus": psutil.cpu_count(),
        "python": sys.version.split()[0],
        "platform": sys.platform,
        "quick": quick,
        "pid": os.getpid(),
    }
    return out


def bench_capture_latency(out: dict[str, Any], quick: bool) -> None:
    """Issue 12's capture -> detection at 10 frames/s: ``bench capture --track`` (the real
    wiring's camera, hue, nn and fusion, each its own process) on a lake-camera approach
    rendered here, a few runs pooled; baseline: each detector's own work on the frame in the
    same runs (the track's: hue's capture -> detection)."""
    import tempfile

    from swarmdock.tools.bench import capture
    from swarmdock.tools.dataset import write_lake_video

    console.print("  capture -> detection on a recording (issue 12) ...")
    frames = 60 if quick else 150
    with tempfile.TemporaryDirectory(prefix="swarmdock-bench-video-") as tmp:
        video, _truth = write_lake_video(Path(tmp), frames, 8, progress=False)
        runs = [
            capture.run(
                video,
                seconds=5.0 if quick else 20.0,
                warmup_s=2.0 if quick else 5.0,
                keep_samples=True,
                track=True,
            )
            for _ in range(1 if quick else 3)
        ]
    for d in capture.DETECTORS:
        by_run = [r["detectors"][d]["samples_ms"] for r in runs]
        own = statistics.median(r["detectors"][d]["own_work_ms"]["p50"] or 0.0 for r in runs)
        if any(by_run):
            out[f"capture_to_detection_ms_{d}"] = _p50_against(
                by_run,
                own,
                f"{d}: a lake-camera approach ({frames} frames, seed 8) played by the video "
                "driver at 10 frames/s through the real wiring's camera, hue, nn and fusion (one "
                "process each, raw frames), by the vehicle's stamps (the detection's publication less "
                "the frame's capture); baseline: the detector's own work on the frame, same runs",
            )
    by_run = [r["track"]["samples_ms"] for r in runs]
    hue_ms = out.get("capture_to_detection_ms_hue", {}).get("value")
    if any(by_run) and hue_ms:
        out["capture_to_track_ms"] = _p50_against(
            by_run,
            hue_ms,
            "the same runs with the fusion (its own process): each frame's first track less the "
            "frame's capture, what docking steers by; baseline: hue's capture -> detection (the "
            "track closes on it)",
        )


#: metrics that only a full run measures (``--quick`` leaves them out)
FULL_ONLY = frozenset({"vehicle_cpu_cores_30fps_own_clock", "vehicle_cpu_cores_30fps_onboard"})

#: issues 14's, 11's and 12's speed and size targets: metric -> (what is compared, how, bound)
TARGETS: dict[str, tuple[str, str, float]] = {
    "hue_fps": ("ratio", ">=", 0.95),
    "nn_fps": ("value", ">=", 100.0),
    "nn_map50": ("value", ">=", 0.97),
    "fusion_cycle_us": ("ratio", "<=", 2.0),
    "frame_to_command_ms": ("value", "<=", 3.0),
    "frame_to_command_ms_p99": ("value", "<=", 10.0),
    "vehicle_cpu_cores": ("value", "<=", 0.3),
    "vehicle_cpu_cores_30fps": ("value", "<=", 0.6),
    # the same bounds for the layout a real aPad runs best (the issue leaves the layout open)
    "frame_to_command_ms_onboard": ("value", "<=", 3.0),
    "frame_to_command_ms_onboard_p99": ("value", "<=", 10.0),
    "vehicle_cpu_cores_onboard": ("value", "<=", 0.3),
    "vehicle_cpu_cores_30fps_onboard": ("value", "<=", 0.6),
    "vehicle_rss_mb": ("value", "<=", 1000.0),
    "vehicle_rss_mb_composed": ("value", "<=", 400.0),
    "sim_speedup": ("value", ">=", 10.0),
    # issue 12: capture -> detection p50 at 10 frames/s, on a recording
    "capture_to_detection_ms_hue": ("value", "<=", 15.0),
    "capture_to_detection_ms_nn": ("value", "<=", 15.0),
}


def with_targets(result: dict[str, Any]) -> dict[str, Any]:
    """Each metric that has a target gets ``target``: what is compared (its value or its
    ratio), how, the bound, and whether this run met it."""
    for name, (on, op, bound) in TARGETS.items():
        r = result.get(name)
        if not isinstance(r, dict) or r.get(on) is None:
            continue
        got = float(r[on])
        r["target"] = {
            "on": on,
            "op": op,
            "value": bound,
            "met": got >= bound if op == ">=" else got <= bound,
        }
    return result


def _table(result: dict[str, Any]) -> None:
    t = Table(title="swarmdock bench")
    for col in ("metric", "value", "baseline", "ratio", "runs", "spread (min-max)", "target"):
        t.add_column(col)
    for name, r in result.items():
        if name.startswith("_"):
            continue
        sp = r.get("spread")
        tg = r.get("target")
        t.add_row(
            name,
            f"{r['value']:.3g} {r['unit']}",
            f"{r['baseline']:.3g}",
            f"{r['ratio']:.2f}" if r.get("ratio") else "-",
            str(r.get("runs", "")),
            f"{sp['min']:.3g}-{sp['max']:.3g}" if sp else "",
            f"{tg['on']} {tg['op']} {tg['value']:g}: {'met' if tg['met'] else 'not met'}"
            if tg
            else "",
        )
    Console().print(t)
    prof = result.get("_profile")
    if prof:
        p = Table(title="frame -> command: where the time goes")
        cols = ("piece", "JPEG frames (baseline)", "raw frames", "on board, own stamps")
        for col in cols:
            p.add_column(col)
        board = prof.get("hops_onboard_ms") or {}
        for name, ms in prof["hops_ms"].items():
            other = (prof["hops_ms_raw"].get(name), board.get(name))
            p.add_row(
                name, f"{ms:.2f} ms", *(f"{v:.2f} ms" if v is not None else "-" for v in other)
            )
        Console().print(p)
        k = Table(
            title="its pieces in one process: one after another, and each after 100 ms asleep "
            "or spinning"
        )
        for col in ("piece", "hot", "after 100 ms asleep", "after 100 ms spinning"):
            k.add_column(col)
        cold = prof.get("kernels_cold_us") or {}
        busy = prof.get("kernels_busy_us") or {}
        for name, us in prof["kernels_us"].items():
            k.add_row(
                name,
                f"{us:.0f} us",
                *(f"{d[name]:.0f} us" if name in d else "-" for d in (cold, busy)),
            )
        for name, us in (prof.get("handoff_us") or {}).items():
            k.add_row(
                f"a hand-off between two threads, {name}",
                f"{us['hot']:.0f} us",
                f"{us['after 100 ms asleep']:.0f} us",
                "-",
            )
        Console().print(k)
        cores = prof.get("process_cpu_cores") or {}
        if cores:
            c = Table(title="CPU per process at 10 frames/s (cores; camera with the rendering)")
            for name in cores:
                c.add_column(name)
            c.add_row(*(f"{v:.3f}" for v in cores.values()))
            Console().print(c)


def entry(name: str, argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog=f"swarmdock bench {name}",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--quick", action="store_true", help="a smoke run (under two minutes)")
    args = parser.parse_args(argv)
    result = (
        bench_render(60 if args.quick else 300)
        if name == "render"
        else with_targets(run_all(args.quick))
    )
    if args.json:
        print(json.dumps(result))
    else:
        _table(result)
    return 0
