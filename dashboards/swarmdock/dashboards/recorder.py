"""The shore operator dashboard: records what the swarm says on the bus into rerun.

Subscribes (read-only) to the ground truth, camera frames, detections, tracks, docking state
and events, speed commands, charge status and aMussel status, and logs them on the vehicle's
clock (a ``time`` timestamp timeline on the wall clock, ``sim_time`` on the simulator's): the
vehicle and aMussels on a map, the camera image, the filter's estimate against the detections,
the docking phase as a state timeline, and an event log. Writes an ``.rrd`` file (``rerun FILE``
opens it) or serves it live: a gRPC server and rerun's web viewer on configurable ports, the
viewer's URL logged.
"""

from __future__ import annotations

import argparse
import logging
import math
import threading
import urllib.parse
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import rerun as rr
from pydantic import Field

from swarmdock.dashboards import blueprints
from swarmdock.edge.mounting import upright
from swarmdock.runtime.bus import Bus
from swarmdock.runtime.service import Runtime, ServiceSpec
from swarmdock.runtime.settings import ServiceSettings
from swarmdock.schemas import KeyError_, imaging
from swarmdock.schemas import messages as m
from swarmdock.schemas.keys import Keys

log = logging.getLogger("swarmdock.dashboard")

#: stamps at or after 2001-09-09 are the wall clock; the simulator's clock starts at zero
WALL_CLOCK_FROM_NS = 1_000_000_000 * 1_000_000_000


def set_stamp(rec: rr.RecordingStream, stamp_ns: int) -> None:
    """Put what is logged next at this bus stamp: on a ``time`` timestamp timeline when the
    stamp is the wall clock (a real aPad), on ``sim_time`` (seconds since the simulator's start)
    when it is the simulator's."""
    if stamp_ns >= WALL_CLOCK_FROM_NS:
        rec.set_time("time", timestamp=stamp_ns * 1e-9)
    else:
        rec.set_time("sim_time", duration=stamp_ns * 1e-9)


def serve_live(rec: rr.RecordingStream, *, grpc_port: int, web_port: int, host: str) -> str:
    """Serve ``rec`` over gRPC and rerun's web viewer over HTTP; returns the viewer's URL (the
    page connects itself to the gRPC server, which buffers what was logged before it opened)."""
    grpc_url = rec.serve_grpc(grpc_port=grpc_port)
    rr.serve_web_viewer(web_port=web_port, open_browser=False, connect_to=grpc_url)
    grpc_url = grpc_url.replace("127.0.0.1", host).replace("0.0.0.0", host)
    return f"http://{host}:{web_port}/?url={urllib.parse.quote(grpc_url, safe='')}"


#: box colours over the camera image, per detector (and the same colours in the offset plot)
DETECTOR_COLOURS = {"hue": [230, 60, 60], "nn": [60, 200, 250], "ir": [250, 250, 250]}
TRACK_COLOUR = [250, 220, 40]
#: half the outline's width, in camera pixels
BOX_LINE_PX = {"hue": 2.0, "nn": 4.5}


#: the detectors' offsets are markers, the track a line through them: once the track followed
#: the detections closely, a track line drawn over detector lines hid them. Hue's cross pokes
#: out of the network's diamond and the diamond shows between the cross's arms, so where they
#: agree both stay visible whichever the viewer draws on top
_MARKERS = {
    "hue": (rr.components.MarkerShape.Cross, 8.0),
    "nn": (rr.components.MarkerShape.Diamond, 4.5),
}


def _series_styles(rec: rr.RecordingStream) -> None:
    """Each source's offsets in its box colour (ex bright, ey darker), named in the legend, so
    the one offset plot reads like the paper's Figures 16 and 24."""
    for source, rgb in [*DETECTOR_COLOURS.items(), ("track", TRACK_COLOUR)]:
        if source == "ir":
            continue
        for axis, shade in (("ex", 1.0), ("ey", 0.6)):
            colour = [[int(c * shade) for c in rgb]]
            name = [f"{source} {axis}"]
            style: Any = (
                rr.SeriesPoints(
                    colors=colour,
                    names=name,
                    markers=[_MARKERS[source][0]],
                    marker_sizes=[_MARKERS[source][1]],
                )
                if source in _MARKERS
                else rr.SeriesLines(colors=colour, names=name, widths=[2.5])
            )
            rec.log(f"image_coords/{source}/{axis}", style, static=True)


def detector_box(name: str, xyxy_px: tuple[float, float, float, float], score: float) -> rr.Boxes2D:
    """A detector's box over the upright camera image, in its colour (``replay --rrd`` draws
    them the same way)."""
    return rr.Boxes2D(
        array=[list(xyxy_px)],
        array_format=rr.Box2DFormat.XYXY,
        colors=[DETECTOR_COLOURS[name]],
        labels=[f"{name} {score:.2f}"],
        # both usually box the same cap: the network's thick outline under the hue detector's
        # thin one, so each stays visible
        radii=[BOX_LINE_PX.get(name, 2.0)],
        draw_order=30.0 if name == "hue" else 20.0,
    )


def upright_jpeg(payload: bytes, mounting: m.Mounting) -> tuple[bytes, tuple[int, int]] | None:
    """A frame's JPEG turned world-upright (as an operator wants to see it), and its size; None
    when the bytes do not decode."""
    img = cv2.imdecode(np.frombuffer(payload, np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        return None
    if mounting == m.Mounting.UPRIGHT:
        return payload, (img.shape[1], img.shape[0])
    up = upright(img, mounting)
    ok, buf = cv2.imencode(".jpg", up, [int(cv2.IMWRITE_JPEG_QUALITY), 80])
    return (bytes(buf), (up.shape[1], up.shape[0])) if ok else None


class SwarmRecorder:
    def __init__(
        self,
        bus: Bus,
        keys: Keys,
        *,
        out: Path | None,
        serve: bool = False,
        frame_every: int = 5,
        status_every_s: float = 5.0,
        grpc_port: int = 9876,
        web_port: int = 9090,
        host: str = "127.0.0.1",
    ) -> None:
        # live, chunks of a second: a web viewer ingests fewer, larger chunks far faster (the
        # operator's view lags by up to a second, which the WiFi does anyway)
        batching = rr.ChunkBatcherConfig(flush_tick=1.0) if serve and out is None else None
        self.rec = rr.RecordingStream("swarmdock", recording_id=None, batcher_config=batching)
        #: the live web viewer's address (None when recording to a file)
        self.url: str | None = None
        if out is not None:
            out.parent.mkdir(parents=True, exist_ok=True)
            self.rec.save(str(out))
        elif serve:
            self.url = serve_live(self.rec, grpc_port=grpc_port, web_port=web_port, host=host)
        self.frame_every = frame_every
        sub = bus.subscribe
        self.world = sub(m.SimWorldState, keys.sim_world(), latest_only=True)
        # the camera's JPEG copy: what leaves the vehicle (its own consumers take raw frames)
        self.frames = sub(m.FrameHeader, keys.frame_jpeg("rgb"), latest_only=True, frames=True)
        self.hue = sub(m.Detection, keys.detection("hue"), latest_only=False)
        self.nn = sub(m.Detection, keys.detection("nn"), latest_only=False)
        self.track = sub(m.Track, keys.track(), latest_only=False)
        self.state = sub(m.DockingState, keys.docking_state(), latest_only=True)
        self.events = sub(m.DockingEvent, keys.docking_event(), latest_only=False)
        self.cmd = sub(m.VelocityCommand, keys.velocity_cmd(), latest_only=False)
        self.charge = sub(m.ChargeStatus, keys.charge_status_all(), latest_only=False)
        self.energy = sub(m.DockEnergy, keys.dock_energy_all(), latest_only=False)
        #: per dock, what its board and the charger monitor last said (the docks table)
        self._docks: dict[int, dict[str, Any]] = {}
        self._docks_shown = ""
        self.mussels = sub(m.AMusselStatus, keys.amussel_status_all(), latest_only=False)
        self.swarm = SwarmMapRecorder(bus, keys, self.rec, blueprint=False)
        self.rec.send_blueprint(blueprints.vehicle())
        _series_styles(self.rec)
        self._frame_n = 0
        self.alive = bus.watch_alive(keys.alive_all())
        self._alive_now: frozenset[str] = frozenset()
        self._alive_ever: set[str] = set()
        self._health_shown = ""
        # each live service of the followed aPad asked for its status now and then (its state,
        # what it rejected, its last error), on a thread of its own: a slow reply never holds up
        # the recording
        self.bus, self.keys = bus, keys
        self._status: dict[str, m.ServiceStatus | str] = {}  # a reply, or why there was none
        self._status_lock = threading.Lock()
        self._status_fresh = False
        self._status_stop = threading.Event()
        self._status_thread = threading.Thread(
            target=self._poll_status, args=(status_every_s,), name="status-poll", daemon=True
        )
        self._status_thread.start()
        self._up_size: tuple[int, int] = (0, 0)  # of the last upright camera image
        self._last_phase = ""
        self._trail: list[tuple[float, float]] = []

    def _px(self, ex: float, ey: float) -> tuple[float, float]:
        """Normalised world-upright coordinates -> pixels of the upright camera image."""
        return imaging.norm_to_upright_px(ex, ey, *self._up_size)

    def _draw_detection(self, name: str, d: m.Detection) -> None:
        """The detector's box over the upright camera image (cleared when it finds nothing)."""
        path = f"camera/image/{name}"
        if not d.detected or d.box is None or self._up_size == (0, 0):
            self.rec.log(path, rr.Clear(recursive=False))
            return
        x0, y0 = self._px(d.box.x_min, d.box.y_max)
        x1, y1 = self._px(d.box.x_max, d.box.y_min)
        self.rec.log(path, detector_box(name, (x0, y0, x1, y1), d.score))

    def _draw_track(self, t: m.Track) -> None:
        path = "camera/image/track"
        if not t.valid or self._up_size == (0, 0):
            self.rec.log(path, rr.Clear(recursive=False))
            return
        self.rec.log(
            path,
            rr.Points2D(
                [self._px(t.ex_norm, t.ey_norm)],
                radii=6.0,
                colors=[TRACK_COLOUR],
                labels=["track"],
            ),
        )

    def _t(self, stamp_ns: int) -> None:
        set_stamp(self.rec, stamp_ns)

    def pump(self) -> int:
        """Log everything received since the last call; returns how many messages."""
        n = 0
        r = self.rec
        w = self.world.latest()
        if w is not None:
            s = w.message
            self._t(s.sim_time_ns)
            a = s.apad
            self._trail.append((a.east_m, a.north_m))
            self._trail = self._trail[-3000:]
            r.log(
                "map/apad", rr.Points2D([[a.east_m, a.north_m]], radii=0.55, colors=[40, 90, 200])
            )
            yaw_cam = a.yaw_rad + s.pan_angle_rad
            r.log(
                "map/camera",
                rr.LineStrips2D(
                    [
                        [
                            [a.east_m, a.north_m],
                            [a.east_m + 2 * math.sin(yaw_cam), a.north_m + 2 * math.cos(yaw_cam)],
                        ]
                    ],
                    colors=[250, 200, 40],
                ),
            )
            r.log("map/trail", rr.LineStrips2D([self._trail], colors=[120, 120, 200]))
            r.log(
                "map/amussels",
                rr.Points2D(
                    [[x.pose.east_m, x.pose.north_m] for x in s.amussels],
                    radii=0.08,
                    colors=[220, 30, 30],
                    labels=[x.amussel_id for x in s.amussels],
                ),
            )
            n += 1
        f = self.frames.latest()
        if f is not None:
            self._frame_n += 1
            if self._frame_n % self.frame_every == 0:
                self._t(f.message.capture_ns)
                upright = upright_jpeg(f.payload, f.message.mounting)
                if upright is not None:
                    jpeg, self._up_size = upright
                    r.log("camera/image", rr.EncodedImage(contents=jpeg, media_type="image/jpeg"))
            n += 1
        for name, inbox in (("hue", self.hue), ("nn", self.nn)):
            for d in inbox.take():
                self._t(d.message.capture_ns)
                if d.message.detected:
                    r.log(f"image_coords/{name}/ex", rr.Scalars(d.message.ex_norm))
                    r.log(f"image_coords/{name}/ey", rr.Scalars(d.message.ey_norm))
                self._draw_detection(name, d.message)
                n += 1
        for t in self.track.take():
            self._t(t.message.capture_ns)
            if t.message.valid:
                r.log("image_coords/track/ex", rr.Scalars(t.message.ex_norm))
                r.log("image_coords/track/ey", rr.Scalars(t.message.ey_norm))
            self._draw_track(t.message)
            n += 1
        st = self.state.latest()
        if st is not None and st.message.phase.value != self._last_phase:
            self._t(st.message.publish_ns)
            self._last_phase = st.message.phase.value
            r.log("docking/phase", rr.StateChange(state=self._last_phase))
            r.log(
                "docking/log",
                rr.TextLog(f"{self._last_phase}: {st.message.reason}", level="INFO"),
            )
            n += 1
        for e in self.events.take():
            self._t(e.message.publish_ns)
            level = (
                "WARN"
                if e.message.kind
                in (
                    m.DockingEventKind.GRASP_FAILED,
                    m.DockingEventKind.SAFE_STOP,
                    m.DockingEventKind.ATTEMPT_FAILED,
                )
                else "INFO"
            )
            r.log(
                "docking/log",
                rr.TextLog(f"{e.message.kind.value}: {e.message.message}", level=level),
            )
            n += 1
        for c in self.cmd.take():
            self._t(c.message.publish_ns)
            r.log("cmd/surge_mps", rr.Scalars(c.message.surge_mps))
            r.log("cmd/sway_mps", rr.Scalars(c.message.sway_mps))
            r.log("cmd/yaw_rate_radps", rr.Scalars(c.message.yaw_rate_radps))
            n += 1
        for ch in self.charge.take():
            self._t(ch.message.capture_ns)
            board = ch.message
            r.log(f"docks/{board.dock_index}/charging", rr.Scalars(float(board.charging)))
            self._docks.setdefault(board.dock_index, {}).update(
                latch=board.latch.value,
                charging=board.charging,
                board_amussel=board.amussel_id,
                power_w=board.coil_voltage_v * board.coil_current_a if board.charging else 0.0,
            )
            n += 1
        for en in self.energy.take():
            self._t(en.message.capture_ns)
            mon = en.message
            r.log(f"docks/{mon.dock_index}/energy_wh", rr.Scalars(mon.energy_wh))
            self._docks.setdefault(mon.dock_index, {}).update(
                session_wh=mon.session_energy_wh,
                energy_wh=mon.energy_wh,
                amussel=mon.amussel_id,
                amussel_soc=mon.amussel_soc,
                alarms=[a.value for a in mon.alarms],
            )
            n += 1
        n += self._docks_table()
        for ms in self.mussels.take():
            self._t(ms.message.capture_ns)
            r.log(f"amussels/{ms.message.amussel_id}/soc", rr.Scalars(ms.message.battery_soc))
            n += 1
        n += self._health()
        n += self.swarm.pump()
        return n

    def _docks_table(self) -> int:
        """Per dock: latch, charging, which aMussel (the charger monitor's, else the board's),
        power, energy this session and in all, alarms; logged when any of it changes."""
        rows = []
        for i in sorted(self._docks):
            d = self._docks[i]
            who = d.get("amussel") or d.get("board_amussel") or "-"
            soc = d.get("amussel_soc")
            rows.append(
                f"| {i} | {d.get('latch', '?')} | {'yes' if d.get('charging') else 'no'} | "
                f"{who}{f' ({soc:.0%})' if soc is not None else ''} | "
                f"{d.get('power_w', 0.0):.1f} | {d.get('session_wh', 0.0):.2f} | "
                f"{d.get('energy_wh', 0.0):.2f} | {', '.join(d.get('alarms', [])) or '-'} |"
            )
        table = (
            "| dock | latch | charging | aMussel | power W | session Wh | total Wh | alarms |\n"
            "| --- | --- | --- | --- | --- | --- | --- | --- |\n" + "\n".join(rows)
        )
        if not rows or table == self._docks_shown:
            return 0
        self._docks_shown = table
        self.rec.log("docks/table", rr.TextDocument(table, media_type=rr.MediaType.MARKDOWN))
        return 1

    def _own_service(self, alive_key: str) -> str | None:
        """The service of a liveliness token of the followed aPad (None: another's, or none)."""
        try:
            vehicle, service = self.keys.parse_alive(alive_key)
        except KeyError_:
            return None
        return service if vehicle == self.keys.vehicle_id else None

    def _poll_status(self, every_s: float) -> None:
        while not self._status_stop.wait(every_s):
            for key in sorted(self._alive_now):
                service = self._own_service(key)
                if service is None:
                    continue
                reply: m.ServiceStatus | str
                try:
                    reply = self.bus.request(
                        self.keys.service_status(service), m.ServiceStatus, timeout_s=1.0
                    )
                except Exception as exc:  # no answer, a bad one, or the bus going down
                    reply = str(exc)[:120]
                with self._status_lock:
                    self._status[service] = reply
                    self._status_fresh = True

    def _status_cells(self, alive_key: str) -> str:
        service = self._own_service(alive_key)
        with self._status_lock:
            st = self._status.get(service) if service is not None else None
        if st is None:
            return " | | |"
        if isinstance(st, str):
            return f" no status | | {st.replace('|', '/')} |"
        rejected = sum(st.rejected.values())
        return f" {st.state.value} | {rejected} | {st.last_error[:80].replace('|', '/') or '-'} |"

    def _health(self) -> int:
        """Which services are alive (their liveliness tokens) and what each says of itself
        (state, messages rejected, last error), as a table, and a log of every up / down: a
        service that went down is a warning the operator sees at once."""
        now = frozenset(self.alive.alive())
        with self._status_lock:
            fresh, self._status_fresh = self._status_fresh, False
        if now == self._alive_now and not fresh:
            return 0
        gone, came = self._alive_now - now, now - self._alive_now
        self._alive_ever |= now
        self._alive_now = now
        for key, up in [(k, False) for k in sorted(gone)] + [(k, True) for k in sorted(came)]:
            self.rec.log(
                "health/events",
                rr.TextLog(
                    f"{_service_name(key)} {'up' if up else 'DOWN'}", level="INFO" if up else "WARN"
                ),
            )
        rows = [
            f"| {_service_name(k)} | {'up' if k in now else '**DOWN**'} |{self._status_cells(k)}"
            for k in sorted(self._alive_ever)
        ]
        self._health_shown = (
            "| service @ vehicle | alive | state | rejected | last error |\n"
            "| --- | --- | --- | --- | --- |\n" + "\n".join(rows)
        )
        self.rec.log(
            "health/services",
            rr.TextDocument(self._health_shown, media_type=rr.MediaType.MARKDOWN),
        )
        return 1

    def close(self) -> None:
        self._status_stop.set()
        self._status_thread.join(5.0)
        self.rec.flush()
        self.rec.disconnect()


def _service_name(alive_key: str) -> str:
    """``<ns>/@alive/<vehicle>/<service>`` -> ``service@vehicle``."""
    parts = alive_key.split("/")
    return f"{parts[-1]}@{parts[-2]}" if len(parts) >= 4 else alive_key


def _soc_color(soc: float) -> list[int]:
    """Red when empty, amber at half, green when full."""
    x = max(0.0, min(1.0, soc))
    return [int(230 * (1 - x) + 30 * x), int(40 + 170 * x), 40]


class SwarmMapRecorder:
    """The swarm map from what the vehicles and aMussels report (never the simulator's truth):
    aPads with their trails, free docks and energy; aMussels coloured by battery; a line from
    each aPad to the aMussel whose claim it holds; request counts and batteries over time."""

    def __init__(
        self, bus: Bus, keys: Keys, rec: rr.RecordingStream, *, blueprint: bool = True
    ) -> None:
        self.rec = rec
        if blueprint:  # alone in its recording (the swarm bench, the fleet demo)
            rec.send_blueprint(blueprints.swarm_map())
        self.apads_in = bus.subscribe(m.ApadStatus, keys.apad_status_all(), latest_only=False)
        self.mussels_in = bus.subscribe(
            m.AMusselStatus, keys.amussel_status_all(), latest_only=False
        )
        self.events_in = bus.subscribe(m.RequestEvent, keys.request_event_all(), latest_only=False)
        self.apads: dict[str, m.ApadStatus] = {}
        self.mussels: dict[str, m.AMusselStatus] = {}
        self.requests: dict[str, m.RequestEvent] = {}
        self.trails: dict[str, list[list[float]]] = {}

    def pump(self) -> int:
        r, n, t_ns = self.rec, 0, 0
        for got in self.apads_in.take():
            s = got.message
            self.apads[s.apad_id] = s
            if s.north_m is not None and s.east_m is not None:
                trail = self.trails.setdefault(s.apad_id, [])
                if not trail or trail[-1] != [s.east_m, s.north_m]:
                    trail.append([s.east_m, s.north_m])
                    del trail[:-2000]
            t_ns = max(t_ns, s.publish_ns)
            n += 1
        for ms in self.mussels_in.take():
            self.mussels[ms.message.amussel_id] = ms.message
            set_stamp(r, ms.message.capture_ns)
            r.log(f"swarm/battery/{ms.message.amussel_id}", rr.Scalars(ms.message.battery_soc))
            t_ns = max(t_ns, ms.message.publish_ns)
            n += 1
        for e in self.events_in.take():
            prev = self.requests.get(e.message.request_id)
            if prev is None or (e.message.epoch, e.message.publish_ns) >= (
                prev.epoch,
                prev.publish_ns,
            ):
                self.requests[e.message.request_id] = e.message
            set_stamp(r, e.message.publish_ns)
            r.log(
                "swarm/requests/log",
                rr.TextLog(
                    f"{e.message.request_id} {e.message.state.value} "
                    f"{e.message.apad_id or ''} {e.message.reason}".strip()
                ),
            )
            t_ns = max(t_ns, e.message.publish_ns)
            n += 1
        if not n:
            return 0
        set_stamp(r, t_ns)
        placed = [a for a in self.apads.values() if a.north_m is not None and a.east_m is not None]
        if placed:
            r.log(
                "swarm/map/apads",
                rr.Points2D(
                    [[a.east_m, a.north_m] for a in placed],  # type: ignore[arg-type]
                    # on screen, not in metres: a swarm spans hundreds of metres, an aPad one
                    radii=rr.Radius.ui_points(18.0),
                    colors=[40, 90, 200],
                    labels=[
                        f"{a.apad_id} docks free {len(a.free_docks)} {a.energy_wh:.0f} Wh"
                        for a in placed
                    ],
                ),
            )
            r.log(
                "swarm/map/trails",
                rr.LineStrips2D(list(self.trails.values()), colors=[120, 120, 200]),
            )
        seen = [x for x in self.mussels.values() if x.north_m is not None and x.east_m is not None]
        if seen:
            r.log(
                "swarm/map/amussels",
                rr.Points2D(
                    [[x.east_m, x.north_m] for x in seen],  # type: ignore[arg-type]
                    radii=rr.Radius.ui_points(9.0),
                    colors=[_soc_color(x.battery_soc) for x in seen],
                    labels=[f"{x.amussel_id} {100 * x.battery_soc:.0f} %" for x in seen],
                ),
            )
        active = (
            m.RequestState.CLAIMED,
            m.RequestState.APPROACHING,
            m.RequestState.DOCKED,
            m.RequestState.CHARGING,
        )
        lines = []
        for ev in self.requests.values():
            a = self.apads.get(ev.apad_id or "")
            x = self.mussels.get(ev.amussel_id)
            if (
                ev.state in active
                and a is not None
                and x is not None
                and a.north_m is not None
                and a.east_m is not None
                and x.north_m is not None
                and x.east_m is not None
            ):
                lines.append([[a.east_m, a.north_m], [x.east_m, x.north_m]])
        r.log("swarm/map/claims", rr.LineStrips2D(lines, colors=[250, 170, 30]))
        states = [e.state for e in self.requests.values()]
        r.log(
            "swarm/requests/open",
            rr.Scalars(sum(s in (m.RequestState.OPEN, m.RequestState.FAILED) for s in states)),
        )
        r.log("swarm/requests/active", rr.Scalars(sum(s in active for s in states)))
        r.log(
            "swarm/requests/served",
            rr.Scalars(
                sum(s in (m.RequestState.RELEASED, m.RequestState.RELOCATED) for s in states)
            ),
        )
        return n


class DashboardSettings(ServiceSettings):
    #: the recording file; ignored when serving live
    out: Path | None = Path("swarmdock.rrd")
    #: live instead: a gRPC server for viewers and rerun's web viewer over HTTP
    serve: bool = False
    grpc_port: int = Field(default=9876, ge=1, le=65535)
    web_port: int = Field(default=9090, ge=1, le=65535)
    #: the host name the logged viewer URL uses (what the operator's browser reaches)
    url_host: str = "127.0.0.1"
    #: the aPad followed in detail (camera, detections, docking, docks); default this
    #: service's own vehicle id. The swarm map shows every aPad whatever this says
    follow: str | None = Field(default=None, pattern=r"^[A-Za-z0-9_-]{1,64}$")
    #: log every n-th camera frame (the camera runs at 10-30 frames/s; the operator needs less)
    frame_every: int = Field(default=5, ge=1)


def main(settings: DashboardSettings, rt: Runtime) -> None:
    keys = rt.keys if settings.follow is None else Keys(rt.keys.namespace, settings.follow)
    recorder = SwarmRecorder(
        rt.bus,
        keys,
        out=None if settings.serve else settings.out,
        serve=settings.serve,
        frame_every=settings.frame_every,
        grpc_port=settings.grpc_port,
        web_port=settings.web_port,
        host=settings.url_host,
    )
    log.info(f"following {keys.vehicle_id} in detail and the whole swarm on its map")
    if recorder.url is not None:
        log.info(f"live dashboard: open {recorder.url}")
        rt.detail["url"] = recorder.url
    elif settings.out is not None:
        log.info(f"recording to {settings.out} (open it with: rerun {settings.out})")
    try:
        while not rt.stop.is_set():
            rt.bus.wait(0.1)
            rt.detail["logged"] = rt.detail.get("logged", 0) + recorder.pump()
    finally:
        recorder.close()


def _flags(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, help="recording file (.rrd; default swarmdock.rrd)")
    parser.add_argument(
        "--serve",
        action="store_true",
        help="live instead of a file: rerun's web viewer on --web-port (its URL is logged) fed "
        "by a gRPC server on --grpc-port, which native viewers reach with `rerun --connect`",
    )
    parser.add_argument("--web-port", type=int, help="web viewer HTTP port (default 9090)")
    parser.add_argument("--grpc-port", type=int, help="gRPC port (default 9876)")


def _apply(args: argparse.Namespace) -> dict[str, Any]:
    out: dict[str, Any] = {}
    if args.out:
        out["out"] = str(args.out)
    if args.serve:
        out["serve"] = True
    if args.web_port is not None:
        out["web_port"] = args.web_port
    if args.grpc_port is not None:
        out["grpc_port"] = args.grpc_port
    return out


SPEC = ServiceSpec(
    "dashboard",
    DashboardSettings,
    main,
    add_flags=_flags,
    apply_flags=_apply,
    description="Shore operator dashboard: records one aPad's bus traffic "
    "into a rerun recording (or serves it live).",
)


def entry(argv: list[str]) -> int:
    return SPEC.entry(argv)
