"""Simulated twins of the aPad's devices. They speak to the ``sim`` service over the bus (the
simulator's own hardware keys), so the services above them run unchanged against the
simulator or the real aPad.
"""

from __future__ import annotations

import time

from swarmdock.edge.interfaces import (
    Camera,
    CameraFrame,
    DockBoards,
    DockReading,
    GpsReading,
    ImuReading,
    MotionDriver,
    PanDrive,
    PanReading,
)
from swarmdock.runtime.service import Runtime
from swarmdock.schemas import messages as m
from swarmdock.schemas.keys import dock_from_key
from swarmdock.schemas.vehicle import DOCK_INDICES, dock_bearing_rad
from swarmdock.sim.physics import wrap_pi
from swarmdock.sim.render import CameraModel, Renderer


class _SimWorldFeed:
    """The latest ground-truth world state published by the simulator."""

    def __init__(self, rt: Runtime) -> None:
        self.inbox = rt.bus.subscribe(m.SimWorldState, rt.keys.sim_world(), latest_only=True)
        self.world: m.SimWorldState | None = None

    def latest(self) -> m.SimWorldState | None:
        got = self.inbox.latest()
        if got is not None:
            self.world = got.message
        return self.world


class SimCamera(Camera):
    """Renders the camera's view of the latest world state (the camera twin)."""

    def __init__(
        self, rt: Runtime, *, seed: int, channel: str = "rgb", camera: CameraModel | None = None
    ) -> None:
        self.rt = rt
        self.channel = channel
        self.renderer = Renderer(camera, seed=seed)
        self.mounting = self.renderer.camera.mounting
        self.feed: _SimWorldFeed | None = None
        self._last_world_ns = -1

    def connect(self) -> None:
        self.feed = _SimWorldFeed(self.rt)

    def disconnect(self) -> None:
        self.feed = None

    def read(self, now_ns: int) -> CameraFrame | None:
        assert self.feed is not None, "connect() first"
        world = self.feed.latest()
        if world is None:
            return None
        t0 = time.thread_time()  # this thread's CPU: a lower bound (OpenCV may use others)
        out = self.renderer.render(world, channel=self.channel)
        self.sim_cpu_s += time.thread_time() - t0
        return CameraFrame(out.raw, world.sim_time_ns, self.channel)

    def world(self) -> m.SimWorldState | None:
        return self.feed.world if self.feed else None


class SimPan(PanDrive):
    def __init__(self, rt: Runtime) -> None:
        self.rt = rt
        self.feed: _SimWorldFeed | None = None
        self._target = (0, 0.0)

    def connect(self) -> None:
        self.feed = _SimWorldFeed(self.rt)
        self.pub = self.rt.bus.publisher(self.rt.keys.sim_pan(), latest_only=False)

    def disconnect(self) -> None:
        self.feed = None

    def command(self, dock_index: int, fine_offset_rad: float) -> None:
        self._target = (dock_index, fine_offset_rad)
        self.pub.put(
            m.PanCommand(**self.rt.stamp(), dock_index=dock_index, fine_offset_rad=fine_offset_rad)
        )

    def reading(self) -> PanReading | None:
        assert self.feed is not None, "connect() first"
        world = self.feed.latest()
        if world is None:
            return None
        target = wrap_pi(dock_bearing_rad(self._target[0]) + self._target[1])
        return PanReading(
            world.pan_angle_rad, target, world.pan_dock_index, world.pan_moving, world.sim_time_ns
        )


class SimDockBoards(DockBoards):
    def __init__(self, rt: Runtime) -> None:
        self.rt = rt
        self._readings: dict[int, DockReading] = {}

    def connect(self) -> None:
        self.inbox = self.rt.bus.subscribe(
            m.ChargeStatus, self.rt.keys.sim_dock_all(), latest_only=False
        )
        self.pubs = [
            self.rt.bus.publisher(self.rt.keys.sim_latch(i), latest_only=False)
            for i in DOCK_INDICES
        ]

    def disconnect(self) -> None:
        pass

    def set_latch(self, dock_index: int, close: bool) -> None:
        action = m.LatchAction.CLOSE if close else m.LatchAction.OPEN
        self.pubs[dock_index].put(
            m.LatchCommand(**self.rt.stamp(), dock_index=dock_index, action=action)
        )

    def reading(self, dock_index: int) -> DockReading | None:
        for got in self.inbox.take():
            s = got.message
            if dock_from_key(got.key) != s.dock_index:
                continue  # a board answering for another dock's key: ignore it
            self._readings[s.dock_index] = DockReading(
                s.dock_index,
                s.latch,
                s.charging,
                s.coil_voltage_v,
                s.coil_current_a,
                s.amussel_id,
                s.capture_ns,
            )
        return self._readings.get(dock_index)


class SimMotion(MotionDriver):
    def __init__(self, rt: Runtime) -> None:
        self.rt = rt

    def connect(self) -> None:
        self.pub = self.rt.bus.publisher(self.rt.keys.sim_velocity(), latest_only=True)
        self.imu_in = self.rt.bus.subscribe(m.ImuSample, self.rt.keys.sim_imu(), latest_only=True)
        self.gps_in = self.rt.bus.subscribe(m.GpsFix, self.rt.keys.sim_gps(), latest_only=True)
        self._imu: ImuReading | None = None
        self._gps: GpsReading | None = None

    def disconnect(self) -> None:
        pass

    def send_speed_refs(self, surge_mps: float, sway_mps: float, yaw_rate_radps: float) -> None:
        self.pub.put(
            m.VelocityCommand(
                **self.rt.stamp(),
                surge_mps=surge_mps,
                sway_mps=sway_mps,
                yaw_rate_radps=yaw_rate_radps,
            )
        )

    def imu(self) -> ImuReading | None:
        got = self.imu_in.latest()
        if got is not None:
            s = got.message
            self._imu = ImuReading(
                s.roll_rad,
                s.pitch_rad,
                s.yaw_rad,
                s.roll_rate_radps,
                s.pitch_rate_radps,
                s.yaw_rate_radps,
                s.accel_x_mps2,
                s.accel_y_mps2,
                s.accel_z_mps2,
                s.capture_ns,
            )
        return self._imu

    def gps(self) -> GpsReading | None:
        got = self.gps_in.latest()
        if got is not None:
            s = got.message
            self._gps = GpsReading(s.north_m, s.east_m, s.std_m, s.rtk, s.capture_ns)
        return self._gps
