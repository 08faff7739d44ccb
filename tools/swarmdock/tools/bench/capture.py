"""``swarmdock bench capture``: capture -> detection latency on a recording, as a real aPad runs.

Issue 12's target is a capture -> detection p50 of at most 15 ms at 10 frames/s. This starts
what ``swarmdock up --real --services camera hue nn`` starts (the real vehicle's wiring, each
service its own process around an embedded router, on the wall clock), with the camera's
video driver playing VIDEO at its own frame rate (looping at its end) and no pan board, lets
it run ``--warmup`` seconds, then measures for ``--seconds``:

* by the vehicle's own stamps: each detection's publication less its frame's capture time
  (the video driver stamps a frame as it is decoded, as a real camera's driver does), so the
  figure holds the camera service's horizon estimate and frame hand-over, the detector's
  wake-up, decode and work, and its message;
* the same as one more subscriber on the router receives it (what another process, such as
  the fusion, can see at the earliest);
* the detector's own work on the frame (its ``processing_s``), the detections that found a
  cap, the frames the camera published and each process's CPU.

``--track`` adds the fusion and times its track too: each frame's first track less the frame's
capture (what docking steers by). ``--composed`` runs the layout that issue 14's on-board
figures use instead (camera and hue
in one process, on one Zenoh session, the network in another); ``--wiring FILE`` your own
vehicle's wiring (its ``process = ...`` groups too).

One machine, so both stamps are on one wall clock. The figures are this machine's and this
file's: on a shared 2-core machine they move from run to run, so give them with the machine's
load. Exit 0 measured, 1 when the stack broke or no detection came, 2 a bad argument or a file
that is not a video.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import psutil
from rich.console import Console
from rich.progress import Progress
from rich.table import Table

from swarmdock.schemas import messages as m
from swarmdock.schemas.codec import decode
from swarmdock.schemas.errors import DecodeError
from swarmdock.tools.errors import StackError, WiringError
from swarmdock.tools.wiring import Wiring

#: issue 12's bound on the capture -> detection p50 (ms)
TARGET_P50_MS = 15.0
DETECTORS = ("hue", "nn")
MOUNTINGS = tuple(x.value for x in m.Mounting)


class NotAVideo(ValueError):
    """The file named is not one OpenCV can play."""


def probe_video(path: Path) -> tuple[float, int]:
    """The file's frame rate and frame count; :class:`NotAVideo` naming what is wrong."""
    if not path.is_file():
        raise NotAVideo(f"{path}: no such file")
    cap = cv2.VideoCapture(str(path))
    try:
        ok, _ = cap.read() if cap.isOpened() else (False, None)
        if not ok:
            raise NotAVideo(f"{path}: OpenCV cannot read a frame from it (not a video?)")
        fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
    finally:
        cap.release()
    if fps <= 0:
        raise NotAVideo(f"{path}: the file gives no frame rate")
    return fps, count


#: one detection as measured: (capture_ns, publish_ns, arrival_ns, processing_s, detected)
Sample = tuple[int, int, int, float, bool]


def sample_of(payload: bytes, arrival_ns: int) -> Sample | None:
    """A detection message's stamps and work, or None when the payload is not a valid one."""
    try:
        d = decode(m.Detection, payload)
    except DecodeError:
        return None
    return (d.capture_ns, d.publish_ns, arrival_ns, d.processing_s, d.detected)


def track_of(payload: bytes) -> m.Track | None:
    """A track message, or None when the payload is not a valid one."""
    try:
        return decode(m.Track, payload)
    except DecodeError:
        return None


def _pcts(ms: list[float]) -> dict[str, float | None]:
    if not ms:
        return {"p50": None, "p95": None, "p99": None}
    p50, p95, p99 = np.percentile(np.asarray(ms), [50, 95, 99])
    return {"p50": round(float(p50), 2), "p95": round(float(p95), 2), "p99": round(float(p99), 2)}


def summarise(samples: list[Sample], *, target_ms: float = TARGET_P50_MS) -> dict[str, Any]:
    """One detector's figures from its samples: (capture_ns, publish_ns, arrival_ns,
    processing_s, detected) per detection message."""
    stamped = [(p - c) * 1e-6 for c, p, _a, _w, _d in samples]
    arrived = [(a - c) * 1e-6 for c, _p, a, _w, _d in samples]
    work = [w * 1e3 for *_x, w, _d in samples]
    out: dict[str, Any] = {
        "detections": len(samples),
        "found": sum(1 for *_x, d in samples if d),
        "capture_to_detection_ms": _pcts(stamped),
        "capture_to_arrival_ms": _pcts(arrived),
        "own_work_ms": _pcts(work),
    }
    p50 = out["capture_to_detection_ms"]["p50"]
    out["target"] = {
        "what": "capture_to_detection_ms p50",
        "bound": target_ms,
        "met": p50 is not None and p50 <= target_ms,
    }
    return out


def run(
    video: Path,
    *,
    mounting: str = "upright",
    seconds: float = 30.0,
    warmup_s: float = 5.0,
    detectors: tuple[str, ...] = DETECTORS,
    encoding: str = "raw",
    config: Path | None = None,
    wiring: Wiring | None = None,
    composed: bool = False,
    progress: bool = False,
    keep_samples: bool = False,
    track: bool = False,
) -> dict[str, Any]:
    """Measure; raises :class:`StackError` when a service exits or never comes up.
    ``wiring``: the vehicle's (default the real aPad's); ``composed``: its services in the
    on-board processes of issue 14 (:data:`~swarmdock.tools.bench.speed.ONBOARD_APART`);
    ``keep_samples``: each detector's every capture -> detection (ms) in ``samples_ms`` too
    (``bench all`` pools several runs' samples); ``track``: the fusion too, and its track timed
    (``track`` in the result)."""
    from swarmdock.tools.bench.speed import ONBOARD_APART
    from swarmdock.tools.launcher import Stack, json_assignment, real_wiring
    from swarmdock.tools.wiring import composed as composed_wiring

    fps, count = probe_video(video)
    camera_args = [
        ("driver", "video"),
        ("source", str(video.resolve())),
        ("mounting", mounting),
        ("pan_driver", "none"),
        ("end_of_file", "loop"),
        ("encoding", encoding),
    ]
    service_args = {"camera": [a for k, v in camera_args for a in ("--set", json_assignment(k, v))]}
    logs = Path(tempfile.mkdtemp(prefix="swarmdock-capture-"))
    samples: dict[str, list[Sample]] = {d: [] for d in detectors}
    #: per detector, and for the track: messages on the key that were not valid ones
    malformed = dict.fromkeys([*detectors, "track"], 0)
    #: the fusion's first track for each frame (by its capture time): (publish_ns, arrival_ns,
    #: valid); a replayed cycle's second track for the same frame is left out
    tracks: dict[int, tuple[int, int, bool]] = {}
    lock = threading.Lock()
    measuring = threading.Event()

    def on_detection(detector: str) -> Any:
        def on(sample: Any) -> None:
            arrival_ns = time.time_ns()
            if not measuring.is_set():
                return
            row = sample_of(sample.payload.to_bytes(), arrival_ns)
            with lock:
                if row is None:  # not a detection (another publisher on the key): counted
                    malformed[detector] += 1
                else:
                    samples[detector].append(row)

        return on

    def on_track(sample: Any) -> None:
        arrival_ns = time.time_ns()
        if not measuring.is_set():
            return
        t = track_of(sample.payload.to_bytes())
        with lock:
            if t is None:
                malformed["track"] += 1
            else:
                tracks.setdefault(t.capture_ns, (t.publish_ns, arrival_ns, t.valid))

    services = ["camera", *detectors, *(["fusion"] if track else [])]
    wiring = wiring or real_wiring()
    if composed:
        wiring = composed_wiring(wiring, apart=ONBOARD_APART)
    stack = Stack(wiring, services=services, service_args=service_args, config=config, log_dir=logs)
    ok = False
    try:
        with stack:
            missing = stack.wait_alive(60)
            if missing:
                raise StackError(f"not alive after 60 s: {', '.join(missing)} (logs in {logs})")
            assert stack.bus is not None
            session = stack.bus.session
            subs = [
                session.declare_subscriber(stack.keys.detection(d), on_detection(d))
                for d in detectors
            ]
            if track:
                subs.append(session.declare_subscriber(stack.keys.track(), on_track))
            try:
                procs = {n: psutil.Process(p.pid) for n, p in stack.procs.items()}

                def frames_published() -> int:
                    st = stack.bus.request(  # type: ignore[union-attr]
                        stack.keys.service_status("camera"), m.ServiceStatus, timeout_s=3.0
                    )
                    return int(st.detail.get("frames", 0)) if st is not None else 0

                time.sleep(warmup_s)
                frames0 = frames_published()
                cpu0 = {n: sum(p.cpu_times()[:2]) for n, p in procs.items()}
                load0 = psutil.cpu_times()
                wall0 = time.monotonic()
                measuring.set()
                with Progress(
                    disable=not progress, transient=True, console=Console(stderr=True)
                ) as bar:
                    task = bar.add_task("measuring", total=seconds)
                    while (left := seconds - (time.monotonic() - wall0)) > 0:
                        time.sleep(min(0.5, left))
                        bar.update(task, completed=min(seconds, time.monotonic() - wall0))
                        dead = stack.dead()
                        if dead:
                            raise StackError(
                                "exited while measuring: "
                                + ", ".join(f"{s} (status {c})" for s, c in dead.items())
                                + f" (logs in {logs})"
                            )
                measuring.clear()
                wall = time.monotonic() - wall0
                frames = frames_published() - frames0
                cpu = {
                    n: round((sum(p.cpu_times()[:2]) - cpu0[n]) / wall, 3) for n, p in procs.items()
                }
                load1 = psutil.cpu_times()
            finally:
                for s in subs:
                    s.undeclare()  # type: ignore[no-untyped-call]
        ok = True
    finally:
        if ok:  # the logs stay where a run failed (its error names the folder)
            shutil.rmtree(logs, ignore_errors=True)
    busy = (sum(load1) - load1.idle) - (sum(load0) - load0.idle)
    total = sum(load1) - sum(load0)
    with lock:
        per = {d: {**summarise(samples[d]), "malformed": malformed[d]} for d in detectors}
        if keep_samples:
            for d in detectors:
                per[d]["samples_ms"] = [(p - c) * 1e-6 for c, p, *_rest in samples[d]]
    out: dict[str, Any] = {}
    if track:
        with lock:
            rows = [(c, p, a, v) for c, (p, a, v) in tracks.items()]
        out["track"] = {
            "frames": len(rows),
            "valid": sum(1 for *_x, v in rows if v),
            "capture_to_track_ms": _pcts([(p - c) * 1e-6 for c, p, _a, _v in rows]),
            "capture_to_arrival_ms": _pcts([(a - c) * 1e-6 for c, _p, a, _v in rows]),
            "malformed": malformed["track"],
        }
        if keep_samples:
            out["track"]["samples_ms"] = [(p - c) * 1e-6 for c, p, _a, _v in rows]
    return {
        **out,
        "video": str(video),
        "video_fps": round(fps, 3),
        "video_frames": count,
        "mounting": mounting,
        "encoding": encoding,
        "wiring": wiring.name,
        "processes": {unit: list(names) for unit, names in stack.units.items()},
        "seconds": round(wall, 1),
        "warmup_s": warmup_s,
        "frames_published": frames,
        "frames_per_s": round(frames / wall, 2),
        "process_cpu_cores": cpu,
        "machine_busy_share": round(busy / total, 3) if total > 0 else None,
        "machine_cpus": psutil.cpu_count(),
        "detectors": per,
    }


def _table(result: dict[str, Any]) -> None:
    table = Table(
        title=f"capture -> detection, {Path(result['video']).name} at "
        f"{result['video_fps']:g} frames/s, processes "
        + " | ".join("+".join(v) for v in result["processes"].values())
        + f", {result['seconds']:g} s "
        f"({result['frames_published']} frames; machine {result['machine_busy_share']:.0%} busy)"
    )
    table.add_column("ms (p50 / p95 / p99)")
    for d in result["detectors"]:
        table.add_column(d, justify="right")

    def cell(fig: dict[str, float | None]) -> str:
        return " / ".join("-" if v is None else f"{v:.1f}" for v in fig.values())

    rows = (
        ("capture -> detection (the vehicle's stamps)", "capture_to_detection_ms"),
        ("capture -> arrival at one more subscriber", "capture_to_arrival_ms"),
        ("  of which the detector's own work", "own_work_ms"),
    )
    per = result["detectors"]
    for label, key in rows:
        table.add_row(label, *(cell(r[key]) for r in per.values()))
    table.add_row(
        "detections (found a cap)", *(f"{r['detections']} ({r['found']})" for r in per.values())
    )
    table.add_row(
        f"target: p50 <= {TARGET_P50_MS:g} ms",
        *("met" if r["target"]["met"] else "not met" for r in per.values()),
    )
    Console().print(table)
    tr = result.get("track")
    if tr is not None:
        print(
            f"track (fusion): {tr['frames']} frames, {tr['valid']} valid; capture -> track "
            f"p50 / p95 / p99 {cell(tr['capture_to_track_ms'])} ms"
        )
    cpu = result["process_cpu_cores"]
    print(
        "CPU (cores): "
        + ", ".join(
            f"{unit} {cpu.get(unit, '-')}" + (f" ({'+'.join(names)})" if names != [unit] else "")
            for unit, names in result["processes"].items()
        )
    )


def entry(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="swarmdock bench capture",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("video", type=Path, help="the recording (any file OpenCV reads)")
    parser.add_argument(
        "--mounting",
        choices=MOUNTINGS,
        default="upright",
        help="how the camera that recorded it was mounted (upright)",
    )
    parser.add_argument(
        "--seconds", type=float, default=30.0, help="how long to measure, after the warm-up (30)"
    )
    parser.add_argument(
        "--warmup", type=float, default=5.0, help="seconds of frames before measuring (5)"
    )
    parser.add_argument(
        "--detector",
        action="append",
        choices=DETECTORS,
        help="a detector to run (repeat; default both)",
    )
    parser.add_argument(
        "--encoding",
        choices=("raw", "jpeg"),
        default="raw",
        help="how frames travel to the detectors (raw: shared memory, the vehicle's default)",
    )
    parser.add_argument(
        "--config", type=Path, help="a vehicle file the services read (their calibration)"
    )
    parser.add_argument(
        "--wiring", type=Path, help="the vehicle's wiring file (default: the real aPad's)"
    )
    parser.add_argument(
        "--composed",
        action="store_true",
        help="camera and hue in one process, the network in another (issue 14's on-board layout)",
    )
    parser.add_argument(
        "--track",
        action="store_true",
        help="the fusion too: each frame's first track timed from the frame's capture",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    if args.seconds <= 0 or args.warmup < 0:
        parser.error("--seconds must be above 0 and --warmup at least 0")
    if args.config is not None and not args.config.is_file():
        parser.error(f"--config {args.config}: no such file")
    detectors = tuple(dict.fromkeys(args.detector or DETECTORS))
    wiring = None
    if args.wiring is not None:
        from swarmdock.tools import wiring as wiring_mod

        try:
            wiring = wiring_mod.load(args.wiring)
        except WiringError as exc:
            parser.error(str(exc))
        need = ("camera", *detectors, *(["fusion"] if args.track else []))
        lacking = [s for s in need if s not in wiring.services]
        if lacking:
            parser.error(f"--wiring {args.wiring}: no service {', '.join(lacking)}")
    try:
        result = run(
            args.video,
            mounting=args.mounting,
            seconds=args.seconds,
            warmup_s=args.warmup,
            detectors=detectors,
            encoding=args.encoding,
            config=args.config,
            wiring=wiring,
            composed=args.composed,
            track=args.track,
            progress=sys.stderr.isatty(),
        )
    except NotAVideo as exc:  # checked before anything starts
        parser.error(str(exc))
    except StackError as exc:
        print(f"swarmdock bench capture: {exc}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(result))
    else:
        _table(result)
    if not any(r["detections"] for r in result["detectors"].values()):
        print("swarmdock bench capture: no detection arrived while measuring", file=sys.stderr)
        return 1
    return 0
