from __future__ import annotations

import math

import numpy as np
import pytest

from swarmdock.schemas import messages as m
from swarmdock.services.fusion.cycle import FusionCycler
from swarmdock.services.fusion.filter import (
    CameraGeometry,
    Estimate,
    TrackingFilter,
    fuse,
    hue_variance,
    scatter_std,
)
from swarmdock.services.fusion.params import FilterParams

MS = 1_000_000
CYCLE = 100 * MS


def test_variances_follow_equations_9_and_10() -> None:
    p = FilterParams()
    assert p.zeta_nn == 0.075
    assert hue_variance(-1.0, p) == pytest.approx(0.1)
    assert hue_variance(1.0, p) == pytest.approx(1.1)
    assert hue_variance(0.0, p) == pytest.approx(0.6)


def test_fusion_by_hand() -> None:
    # hue at (0.2, -0.4): zeta_hue = 0.5 * 0.6 + 0.1 = 0.4; nn at (0.3, -0.5): zeta_nn = 0.075
    (ex, ey), var = fuse((0.2, -0.4), (0.3, -0.5), 0.4, 0.075)
    assert ex == pytest.approx((0.4 * 0.3 + 0.075 * 0.2) / 0.475)
    assert ey == pytest.approx((0.4 * -0.5 + 0.075 * -0.4) / 0.475)
    assert var == pytest.approx(0.4 * 0.075 / 0.475)


def feed(
    f: TrackingFilter,
    n: int,
    *,
    start: int = 1,
    hue: tuple[float, float] | None = (0.1, 0.0),
    nn: tuple[float, float] | None = None,
) -> list:  # type: ignore[type-arg]
    out = []
    for k in range(start, start + n):
        t = k * CYCLE
        if hue:
            f.add("hue", t - 5 * MS, *hue)
        if nn:
            f.add("nn", t - 5 * MS, *nn)
        out.append(f.step(t))
    return out


@pytest.mark.parametrize(
    ("hue", "nn", "sources", "var"),
    [
        ((0.2, -0.4), None, ("hue",), 0.4),
        (None, (0.3, -0.5), ("nn",), 0.075),
        ((0.2, -0.4), (0.3, -0.5), ("hue", "nn"), 0.4 * 0.075 / 0.475),
    ],
)
def test_the_three_cases_initialise_with_their_measurement(hue, nn, sources, var) -> None:  # type: ignore[no-untyped-def]
    f = TrackingFilter()
    (est,) = feed(f, 1, hue=hue, nn=nn)
    expect = {"hue": hue, "nn": nn}
    if len(sources) == 2:
        expect_xy, _ = fuse(hue, nn, 0.4, 0.075)
    else:
        expect_xy = expect[sources[0]]
    assert est.sources == sources
    assert (est.ex_norm, est.ey_norm) == pytest.approx(expect_xy)
    assert est.var_x == pytest.approx(var)


def test_output_only_after_n_consecutive_detections_calm_and_turbulent() -> None:
    calm = feed(TrackingFilter(), 7)
    assert [e.valid for e in calm] == [False] * 5 + [True, True]
    turb = feed(TrackingFilter(turbulent=True), 4)
    assert [e.valid for e in turb] == [False, False, True, True]
    f = TrackingFilter(FilterParams(confirm_max_gap_cycles=0))  # SPEC's rule
    feed(f, 4)
    f.step(5 * CYCLE)  # a gap resets the count before confirmation
    assert [e.valid for e in feed(f, 6, start=6)] == [False] * 5 + [True]


def test_gaps_up_to_the_setting_do_not_break_the_run_to_confirmation() -> None:
    # detections in cycles 1-3, 5, 7, 9 (every other cycle at the end, as the network in fog)
    hits = {1, 2, 3, 5, 7, 9}
    for gap, valid_from in ((0, None), (1, 9), (2, 9)):
        f = TrackingFilter(FilterParams(confirm_max_gap_cycles=gap))
        valid = []
        for k in range(1, 12):
            if k in hits:
                f.add("nn", k * CYCLE - 5 * MS, 0.1, 0.2)
            valid.append(f.step(k * CYCLE).valid)
        first = next((k for k, v in enumerate(valid, 1) if v), None)
        assert first == valid_from, gap
    f = TrackingFilter(FilterParams(confirm_max_gap_cycles=1))
    for k in range(1, 9):  # a gap of two cycles (4, 5) resets the run
        if k not in (4, 5):
            f.add("nn", k * CYCLE - 5 * MS, 0.1, 0.2)
        f.step(k * CYCLE)
    assert not f.confirmed and f.consecutive == 3


def test_the_track_follows_a_cap_that_swings_across_the_image_as_the_apad_turns() -> None:
    # exact network detections of a cap swinging 0.15 -> 0.85 in 0.7 s (the aPad yawing, as
    # in the lake videos): SPEC's variances are relative weights far above the detector's real
    # scatter, so with a small process noise the track lagged the cap by up to 0.2
    f = TrackingFilter()
    xs = [0.15] * 10 + [0.15 + 0.7 * (k / 7) ** 2 for k in range(1, 8)]
    lags = []
    for k, x in enumerate(xs, 1):
        f.add("nn", k * CYCLE - 5 * MS, x, 0.2)
        est = f.step(k * CYCLE)
        lags.append(abs(est.ex_norm - x))
    assert est.valid
    assert max(lags[10:]) < 0.05
    slow = TrackingFilter(FilterParams(accel_noise=1.0))  # the old default: the test can fail
    for k, x in enumerate(xs, 1):
        slow.add("nn", k * CYCLE - 5 * MS, x, 0.2)
        late = slow.step(k * CYCLE)
    assert abs(late.ex_norm - xs[-1]) > 0.1


def test_the_turn_of_the_camera_moves_a_point_as_another_renderer_projects_it() -> None:
    # the harbour camera (a renderer that shares no code with the fusion) looks at water points,
    # then turns right by a few degrees: CameraGeometry.turned must land where it projects them
    import math

    from swarmdock.services.fusion.filter import CameraGeometry
    from swarmdock.sim.harbour import HarbourCamera

    for tilt in (0.0, 0.35):
        before = HarbourCamera(640, 480, 450.0, 0.8, tilt, 0.0, yaw_rad=0.2)
        geo = CameraGeometry(450.0, 640, 480, tilt)
        for turn in (0.05, -0.12):
            after = HarbourCamera(640, 480, 450.0, 0.8, tilt, 0.0, yaw_rad=0.2 + turn)
            for dist, bearing in ((3.0, 0.1), (9.0, -0.3), (1.5, 0.25)):
                xyz = np.array([*before.world(dist, bearing), 0.0])
                (u0,), (v0,), _ = before.to_px(xyz[None])
                (u1,), (v1,), _ = after.to_px(xyz[None])
                ex, ey = geo.turned(u0 / 320 - 1, 1 - v0 / 240, turn)
                assert ex == pytest.approx(u1 / 320 - 1, abs=1e-6)
                assert ey == pytest.approx(1 - v1 / 240, abs=1e-6)
                assert abs(u1 - u0) > 5  # it moved: the test can fail
    # and the service's defaults are the camera twin's (its own projection, camera-relative)
    from swarmdock.services.fusion.config import FusionSettings
    from swarmdock.sim.render import CameraModel

    cam, geo = CameraModel(), FusionSettings().geometry()
    w, h = cam.up_size
    for fwd, right in ((3.0, 0.4), (6.0, -1.0)):
        for turn in (0.04, -0.1):
            c, s_ = math.cos(turn), math.sin(turn)
            a = cam.project(fwd, right, cam.mast_height_m, pitch_rad=cam.tilt_rad, roll_rad=0.0)
            b = cam.project(
                fwd * c + right * s_,
                -fwd * s_ + right * c,
                cam.mast_height_m,
                pitch_rad=cam.tilt_rad,
                roll_rad=0.0,
            )
            assert a is not None and b is not None
            ex, ey = geo.turned(2 * a[0] / w - 1, 1 - 2 * a[1] / h, turn)
            assert (ex, ey) == pytest.approx((2 * b[0] / w - 1, 1 - 2 * b[1] / h), abs=1e-6)


def test_the_imu_turn_between_cycles_is_its_yaw_rate_integrated() -> None:
    from swarmdock.services.fusion.filter import AttitudeHistory

    hist = AttitudeHistory()
    for k in range(21):  # 20 Hz, the rate ramping 0 -> 1 rad/s over the second
        hist.add(k * 50_000_000, 0.0, 0.0, k / 20)
    assert hist.yaw_change(0, 1_000_000_000) == pytest.approx(0.5)
    assert hist.yaw_change(200_000_000, 300_000_000) == pytest.approx(0.025)
    assert hist.yaw_change(1_000_000_000, 1_050_000_000) == pytest.approx(0.05)  # held
    assert hist.yaw_change(1_000_000_000, 1_200_000_000) is None  # not covered
    assert hist.yaw_change(300_000_000, 300_000_000) is None


def _turning_cycler(geometry: CameraGeometry, compensate: bool) -> FusionCycler:
    """The fusion's cycling on the twin's camera, following the aPad's turns or not."""
    return FusionCycler(
        TrackingFilter(FilterParams(), geometry=geometry),
        grace_s=0.05,
        pitch_compensation=False,
        focal_px=525.0,
        up_height_px=640.0,
        yaw_compensation=compensate,
    )


def test_a_coasting_track_follows_the_cap_the_apad_turns_away_from() -> None:
    # both detectors lose the cap (a wave, glare) as the aPad starts to turn right (0 -> 0.5
    # rad/s in 0.2 s): with the IMU's yaw rate the coasting track moves with the cap across the
    # image for the 8 cycles of the gap; without, it stays where the cap was
    from swarmdock.services.fusion.filter import CameraGeometry

    geo = CameraGeometry(525.0, 480, 640, 0.26)

    def rate(t: float) -> float:
        return 0.5 * min(1.0, max(0.0, (t - 2.0) / 0.2))

    def heading(t: float) -> float:  # the integral of rate
        if t <= 2.2:
            return 0.5 * max(0.0, t - 2.0) ** 2 / 0.4
        return 0.05 + 0.5 * (t - 2.2)

    def run(compensate: bool) -> list[float]:
        c = _turning_cycler(geo, compensate)
        cap = (0.5, 0.2)
        errs = []
        for k in range(1, 31):
            t = k * 0.1
            for j in (1, 2):  # the IMU at 20 Hz, a sample ahead of the frame's detections
                ts = round(t + 0.05 * (j - 1), 3)
                c.imu(int(ts * 1e9), roll_rad=0.0, pitch_rad=0.0, yaw_rate_radps=rate(ts))
            cap = geo.turned(*cap, heading(t) - heading(t - 0.1))
            seen = not 20 < k <= 28
            for source in ("hue", "nn"):
                d = _det(source, t, ex=cap[0], found=seen)
                c.detection(d.model_copy(update={"ey_norm": cap[1] if seen else 0.0}))
            (est,) = c.due(int((t + 0.01) * 1e9))
            if 20 < k <= 28:
                errs.append(abs(est.ex_norm - cap[0]))
        assert c.yaw_compensated == (29 if compensate else 0)
        return errs

    assert max(run(True)) < 0.03
    assert max(run(False)) > 0.1


def test_an_imu_spike_no_hull_could_turn_is_left_out_not_followed() -> None:
    """One IMU sample at 40 rad/s (a glitch) among still ones: left out and counted, so the
    track stays on the cap the detectors keep seeing; followed, it would leave the image."""
    from swarmdock.services.fusion.filter import CameraGeometry

    def run(max_rate: float) -> tuple[list[bool], FusionCycler]:
        c = FusionCycler(
            TrackingFilter(FilterParams(), geometry=CameraGeometry(525.0, 480, 640, 0.26)),
            grace_s=0.05,
            pitch_compensation=False,
            focal_px=525.0,
            up_height_px=640.0,
            yaw_compensation=True,
            max_yaw_rate_radps=max_rate,
        )
        valid = []
        for k in range(1, 21):
            t = k * 0.1
            for j in (0, 1):
                rate = 40.0 if (k, j) == (12, 0) else 0.0
                c.imu(int((t + 0.05 * j) * 1e9), roll_rad=0.0, pitch_rad=0.0, yaw_rate_radps=rate)
            c.detection(_det("hue", t, ex=0.1))
            c.detection(_det("nn", t, ex=0.1))
            (est,) = c.due(int((t + 0.01) * 1e9))
            valid.append(est.valid)
        return valid, c

    kept, c = run(3.0)
    assert all(kept[8:]) and c.imu_implausible == 1
    followed, _ = run(100.0)  # the test can fail: a followed spike drops the track
    assert not all(followed[8:])


def _jittery_track(params: FilterParams, noise: float) -> tuple[float, float, float]:
    """The fused track's and the detector's RMSE of ex against a cap gliding across the image
    (the last 60 of 80 cycles) when the network's detections scatter by ``noise``, and that
    scatter as the filter measured it (-1: not measured)."""
    rng = np.random.default_rng(3)
    f = TrackingFilter(params)
    errs, raw = [], []
    for k in range(1, 81):
        t = k * 0.1
        truth = np.array([0.5 * np.sin(0.4 * t), 0.2 + 0.05 * np.cos(0.3 * t)])
        z = truth + rng.normal(0, noise, 2)
        f.add("nn", k * CYCLE - 5 * MS, float(z[0]), float(z[1]))
        est = f.step(k * CYCLE)
        if k > 20:
            assert est.valid
            errs.append(est.ex_norm - truth[0])
            raw.append(z[0] - truth[0])
    std = scatter_std(f.scatter["nn"]) if "nn" in f.scatter else None
    rmse = lambda e: float(np.sqrt(np.mean(np.square(e))))  # noqa: E731
    return rmse(errs), rmse(raw), std if std is not None else -1.0


def test_a_detector_that_scatters_is_smoothed_not_followed() -> None:
    # a real camera's detector jitters by pixels where ours on our renderers scatter ~0.001:
    # the filter measures each source's scatter and weighs it down, so the track averages the
    # jitter instead of following it (issue 12: fused <= 0.8x the best detector)
    fused, detector, scatter = _jittery_track(FilterParams(), 0.02)
    followed, _, _ = _jittery_track(FilterParams(scatter_window=0), 0.02)
    assert 0.015 < scatter < 0.025  # what it measured: the detector's 0.02
    assert fused < 0.8 * detector
    assert followed > 0.85 * detector  # without it, the track follows the jitter
    # a precise detector is followed as before, to the bit
    f_on, f_off = TrackingFilter(), TrackingFilter(FilterParams(scatter_window=0))
    rng = np.random.default_rng(1)
    for k in range(1, 41):
        z = (0.3 + 0.01 * k + rng.normal(0, 0.0005), 0.1 + rng.normal(0, 0.0005))
        for f in (f_on, f_off):
            f.add("nn", k * CYCLE - 5 * MS, *z)
            f.step(k * CYCLE)
    assert f_on.scatter["nn"][8] == 1.0
    assert f_on.ekf.x.tolist() == f_off.ekf.x.tolist()


def test_the_apads_own_turn_is_not_taken_for_scatter() -> None:
    # exact detections of a cap the aPad sweeps across the image by turning left (the yaw
    # rate 0 -> -0.4 rad/s in 3 s): with the IMU the stored measurements move with the turn
    # and the scatter stays ~0; taken as they come, the sweep's curve reads as jitter
    from swarmdock.services.fusion.filter import CameraGeometry

    geo = CameraGeometry(525.0, 480, 640, 0.26)

    def rate(t: float) -> float:
        return -0.4 * min(1.0, t / 3.0)

    def measured(compensate: bool) -> float:
        c = _turning_cycler(geo, compensate)
        cap = (-0.9, 0.2)
        for k in range(1, 31):
            t = k * 0.1
            for j in (1, 2):  # the IMU at 20 Hz, a sample ahead of the frame's detections
                ts = round(t + 0.05 * (j - 1), 3)
                c.imu(int(ts * 1e9), roll_rad=0.0, pitch_rad=0.0, yaw_rate_radps=rate(ts))
            cap = geo.turned(*cap, 0.05 * (rate(t - 0.1) + rate(t)))  # the turn since
            for source in ("hue", "nn"):
                c.detection(_det(source, t, ex=cap[0]).model_copy(update={"ey_norm": cap[1]}))
            c.due(int((t + 0.01) * 1e9))
        assert -0.9 < cap[0] < 0.9  # still in view
        std = scatter_std(c.filt.scatter["nn"])
        assert std is not None
        return std

    assert measured(True) < 0.0005
    assert measured(False) > 4 * measured(True)


def test_pan_movement_flagging_ignores_measurements() -> None:
    f = TrackingFilter(turbulent=True)
    for k in range(1, 6):
        assert f.add("hue", k * CYCLE - MS, 0.1, 0.1, pan_moving=True)
        est = f.step(k * CYCLE)
    assert not est.valid and est.reason == "no target"
    assert f.counts["ignored_pan_moving"] == 5


def test_outputs_outside_the_image_are_not_valid() -> None:
    f = TrackingFilter(turbulent=True)
    for k in range(1, 12):  # a target racing off the right edge
        f.add("hue", k * CYCLE - MS, min(1.0, -0.5 + 0.2 * k), 0.0)
        est = f.step(k * CYCLE)
    for k in range(12, 15):  # no more measurements: the velocity carries it outside [-1, 1]
        est = f.step(k * CYCLE)
    assert f.ekf.x[0] > 1.0
    assert not est.valid and "outside" in est.reason


def test_discontinuation_flushes_after_3_s() -> None:
    f = TrackingFilter(turbulent=True)
    feed(f, 5)
    assert f.latest().valid
    for k in range(6, 6 + 30):  # 3.0 s without measurements
        est = f.step(k * CYCLE)
    assert est.since_measurement_s == pytest.approx(3.0)
    assert f.initialised
    est = f.step(36 * CYCLE)
    assert not f.initialised and not est.valid and f.counts["flushes"] == 1


def test_late_network_measurement_is_replayed_not_fused_as_current() -> None:
    """A network detection that arrives after its frame's cycle gives exactly the estimate it
    would have given on time; fusing it into the current cycle would not."""
    on_time, late, naive = TrackingFilter(), TrackingFilter(), TrackingFilter()
    for k in range(1, 11):
        t = k * CYCLE
        hue = (0.05 * k, -0.03 * k)
        nn = (0.05 * k + 0.02, -0.03 * k)
        for f in (on_time, late, naive):
            f.add("hue", t - 5 * MS, *hue)
        on_time.add("nn", t - 5 * MS, *nn)
        if k > 1:
            late.add("nn", t - CYCLE - 5 * MS, 0.05 * (k - 1) + 0.02, -0.03 * (k - 1))
            naive.add(
                "nn", t - 2 * MS, 0.05 * (k - 1) + 0.02, -0.03 * (k - 1)
            )  # stamped as current
        for f in (on_time, late, naive):
            f.step(t)
    late.add("nn", 10 * CYCLE - 5 * MS, 0.52, -0.3)  # the last one, after its cycle ran
    assert late.counts["replays"] == 10
    np.testing.assert_allclose(late.ekf.x, on_time.ekf.x, atol=1e-12)
    assert late.scatter == on_time.scatter  # the measured scatter is replayed too
    assert not np.allclose(naive.ekf.x, on_time.ekf.x, atol=1e-4)


def test_a_detection_captured_after_a_cycles_end_waits_for_the_next_cycle() -> None:
    """A cycle takes the pending detections captured up to its end, and only those: one of a
    frame captured after it (offered before the cycle ran) is fused by the cycle after."""
    f = TrackingFilter()
    feed(f, 3, hue=(0.1, 0.0))
    f.add("hue", 4 * CYCLE - 5 * MS, 0.1, 0.0)
    f.add("nn", 4 * CYCLE + 20 * MS, 0.12, 0.0)  # the next frame's, offered early
    now = f.step(4 * CYCLE)
    assert now.sources == ("hue",)
    assert [m.source for m in f.pending] == ["nn"]
    after = f.step(5 * CYCLE)
    assert after.sources == ("nn",)
    assert not f.pending
    f.add("hue", 6 * CYCLE - 5 * MS, 0.1, 0.0)  # and pending's newest was reset with it
    assert f.step(6 * CYCLE).sources == ("hue",)


def test_measurements_older_than_the_replay_window_are_discarded() -> None:
    f = TrackingFilter()
    feed(f, 20)
    assert f.add("nn", 5 * CYCLE, 0.0, 0.0) == "older than the replay window"
    assert f.counts["discarded_too_late"] == 1


def test_pitch_compensation_recovers_the_level_camera_view() -> None:
    import math

    from swarmdock.services.fusion.filter import AttitudeHistory, level_ey
    from swarmdock.sim.render import CameraModel

    cam = CameraModel()
    w, h = cam.up_size
    for pitch in (-0.05, 0.0, 0.03, 0.06):
        level = cam.project(3.0, 0.0, cam.mast_height_m - 0.1, pitch_rad=cam.tilt_rad, roll_rad=0.0)
        tilted = cam.project(
            3.0, 0.0, cam.mast_height_m - 0.1, pitch_rad=cam.tilt_rad + pitch, roll_rad=0.0
        )
        assert level is not None and tilted is not None
        ey_level = 1.0 - 2.0 * level[1] / h
        ey_tilted = 1.0 - 2.0 * tilted[1] / h
        assert level_ey(ey_tilted, pitch, focal_px=cam.focal_px, up_height_px=h) == pytest.approx(
            ey_level, abs=1e-9
        )
    hist = AttitudeHistory()
    hist.add(0, 0.0, 0.0)
    hist.add(100_000_000, 0.02, 0.04)
    assert hist.camera_pitch(50_000_000, 0.0) == pytest.approx(0.02)  # pitch, looking ahead
    assert hist.camera_pitch(50_000_000, math.pi / 2) == pytest.approx(0.01)  # roll, to starboard
    assert hist.camera_pitch(5_000_000_000, 0.0) is None  # no attitude that long after
    del w


def test_roll_and_pitch_compensation_recover_the_level_camera_view() -> None:
    """The twin's camera and the harbour camera (independent code) seen at a wave's pitch and
    roll: levelled, every point is where the camera at its mount's tilt saw it."""
    import math

    import numpy as np

    from swarmdock.services.fusion.filter import AttitudeHistory, level
    from swarmdock.sim.harbour import HarbourCamera
    from swarmdock.sim.render import CameraModel

    cam = CameraModel()
    w, h = cam.up_size

    def norm(px: tuple[float, float]) -> tuple[float, float]:
        return 2.0 * px[0] / w - 1.0, 1.0 - 2.0 * px[1] / h

    harbour = HarbourCamera(w, h, cam.focal_px, cam.mast_height_m, cam.tilt_rad, 0.0)
    for fwd, right in ((3.0, 0.0), (2.0, 0.6), (6.0, -1.5)):
        for pitch, roll in ((0.0, 0.04), (0.03, -0.05), (-0.04, 0.02)):
            still = cam.project(fwd, right, cam.mast_height_m, pitch_rad=cam.tilt_rad, roll_rad=0)
            moved = cam.project(
                fwd, right, cam.mast_height_m, pitch_rad=cam.tilt_rad + pitch, roll_rad=roll
            )
            assert still is not None and moved is not None
            got = level(
                *norm(moved[:2]), pitch, roll, focal_px=cam.focal_px, up_width_px=w, up_height_px=h
            )
            assert got == pytest.approx(norm(still[:2]), abs=1e-9)
            # the harbour camera's roll turns the image the same way (the lake camera's the
            # other way: its videos log the roll with the twin's sign, see write_lake_video)
            other = HarbourCamera(w, h, cam.focal_px, cam.mast_height_m, cam.tilt_rad + pitch, roll)
            u, v, _ = other.to_px(np.array([right, fwd, 0.0]))
            u0, v0, _ = harbour.to_px(np.array([right, fwd, 0.0]))
            got = level(
                *norm((float(u), float(v))),
                pitch,
                roll,
                focal_px=cam.focal_px,
                up_width_px=w,
                up_height_px=h,
            )
            assert got == pytest.approx(norm((float(u0), float(v0))), abs=1e-6)
    # without roll, on the centre column, it is the pitch compensation alone
    assert level(0.0, -0.3, 0.05, 0.0, focal_px=cam.focal_px, up_width_px=w, up_height_px=h)[
        1
    ] == pytest.approx(
        __import__("swarmdock.services.fusion.filter", fromlist=["level_ey"]).level_ey(
            -0.3, 0.05, focal_px=cam.focal_px, up_height_px=h
        )
    )
    hist = AttitudeHistory()
    hist.add(0, 0.0, 0.0)
    hist.add(100_000_000, 0.02, 0.04)
    assert hist.camera_attitude(50_000_000, 0.0) == pytest.approx((0.02, 0.01))
    # the camera panned to starboard: the hull's roll is its pitch, the hull's pitch its roll
    assert hist.camera_attitude(50_000_000, math.pi / 2) == pytest.approx((0.01, -0.02))


# -- the cycling, as a pure class ------------------------------------------------------------


def _det(source: str, t_s: float, *, ex: float = 0.1, found: bool = True) -> m.Detection:
    return m.Detection(
        sender_id="t",
        capture_ns=int(t_s * 1e9),
        publish_ns=int(t_s * 1e9),
        source=m.DetectionSource(source),
        frame_seq=int(t_s * 10),
        detected=found,
        ex_norm=ex if found else 0.0,
        ey_norm=0.2 if found else 0.0,
    )


def _cycler() -> FusionCycler:
    return FusionCycler(
        TrackingFilter(FilterParams()),
        grace_s=0.05,
        pitch_compensation=False,
        focal_px=525.0,
        up_height_px=640.0,
    )


def test_each_hue_frame_closes_one_cycle_at_its_capture_time() -> None:
    c = _cycler()
    for i in range(8):
        c.detection(_det("hue", 1.0 + 0.1 * i))
        (est,) = c.due(int((1.0 + 0.1 * i + 0.06) * 1e9))  # detection latency: 60 ms
        assert est.t_ns == int((1.0 + 0.1 * i) * 1e9)
    assert est.valid and est.consecutive >= 6  # N = 6 consecutive frames (calm)
    assert c.due(int(1.8 * 1e9)) == []  # nothing new, not yet late: no empty cycle


def test_network_detections_add_but_never_close_a_cycle() -> None:
    c = _cycler()
    c.detection(_det("hue", 1.0))
    c.due(int(1.01e9))
    c.detection(_det("nn", 1.05))
    assert c.due(int(1.06e9)) == []
    c.detection(_det("hue", 1.1, found=False))
    (est,) = c.due(int(1.12e9))
    assert "nn" in est.sources


def test_when_frames_stop_the_timer_keeps_cycling_every_cycle_s() -> None:
    c = _cycler()
    c.detection(_det("hue", 1.0))
    c.due(int(1.0e9))
    assert c.due(int(1.14e9)) == []  # within cycle + grace: wait for the frame
    (est,) = c.due(int(1.16e9))
    assert est.t_ns == int(1.1e9) and est.since_measurement_s == pytest.approx(0.1)
    (est,) = c.due(int(1.26e9))
    assert est.t_ns == int(1.2e9)


def test_the_water_condition_sets_n() -> None:
    c = _cycler()
    c.set_condition(m.WaterCondition.TURBULENT)
    assert c.filt.required_consecutive == 3
    c.set_condition(m.WaterCondition.CALM)
    assert c.filt.required_consecutive == 6


def test_a_real_cameras_timing_gets_one_cycle_per_frame_and_no_empty_ones() -> None:
    # frames every ~103 ms, each detected ~57 ms (up to 100 ms) after capture; the service polls
    # every 20 ms: the fixed 150 ms wait inserted an empty cycle before almost every frame
    c = _cycler()
    arrivals = []
    for i in range(60):
        capture_s = 1.0 + 0.103 * i
        arrivals.append((capture_s + (0.1 if i % 7 == 0 else 0.057), capture_s))
    estimates = []
    t_s, k = 1.0, 0
    while k < len(arrivals):
        t_s += 0.02
        while k < len(arrivals) and arrivals[k][0] <= t_s:
            c.detection(_det("hue", arrivals[k][1]), now_ns=int(arrivals[k][0] * 1e9))
            k += 1
        estimates += c.due(int(t_s * 1e9))
    frames = {int(cap * 1e9) for _, cap in arrivals}
    assert [e.t_ns for e in estimates if e.t_ns not in frames] == []  # no empty cycles
    assert len(estimates) == len(arrivals)
    assert estimates[-1].valid
    # frames stop: once the next one is overdue, the timer cycles again
    last = estimates[-1].t_ns
    assert c.due(last + int(0.2e9)) == []
    late = c.due(last + int(0.3e9))
    assert len(late) == 1 and late[0].t_ns == last + int(0.1e9)


def test_detections_on_the_vehicles_own_prongs_are_masked_out() -> None:
    prongs = m.BoxNorm(x_min=0.5, y_min=-1.0, x_max=1.0, y_max=-0.5)
    c = FusionCycler(
        TrackingFilter(FilterParams()),
        grace_s=0.05,
        pitch_compensation=False,
        focal_px=525.0,
        up_height_px=640.0,
        self_mask=[prongs],
    )
    on_prong = _det("nn", 1.0, ex=0.8).model_copy(update={"ey_norm": -0.8})
    for i in range(10):
        t = 1.0 + 0.1 * i
        c.detection(on_prong.model_copy(update={"capture_ns": int(t * 1e9)}))
        c.detection(_det("hue", t, found=False))
        (est,) = c.due(int((t + 0.06) * 1e9))
    assert not est.valid and c.masked == 10  # never a track on the vehicle itself
    for i in range(10, 20):
        t = 1.0 + 0.1 * i
        c.detection(_det("hue", t, ex=0.1))  # ey 0.2: outside the mask
        c.detection(_det("nn", t, ex=0.1))
        (est,) = c.due(int((t + 0.06) * 1e9))
    assert est.valid and c.masked == 10


# --- beyond the paper: agreement, gating, reliability, re-acquisition, coasting -------------


@pytest.mark.parametrize("preferred", ["nn", "hue"])
def test_disagreeing_sources_are_not_averaged_the_preferred_one_is_tracked(
    preferred: str,
) -> None:
    """Hue on a red buoy while the network sees the cap (or, with an older network, the network
    on the aPad's own prong while hue sees the cap): averaging the two would steer between
    them; the track follows the preferred detector, and the disagreement is counted."""
    f = TrackingFilter(FilterParams(prefer_on_disagreement=preferred))  # type: ignore[arg-type]
    hue, nn = (0.3, -0.2), (-0.4, -0.8)
    ests = feed(f, 20, hue=hue, nn=nn)
    want, other = (nn, "hue") if preferred == "nn" else (hue, "nn")
    assert ests[-1].valid
    assert ests[-1].ex_norm == pytest.approx(want[0], abs=0.01)
    assert ests[-1].ey_norm == pytest.approx(want[1], abs=0.01)
    # every cycle: the two never agree, so the track stays on the preferred one
    assert f.counts["disagreements"] == 20
    # the other's reliability fell, so its weight (variance / reliability^2) did too
    assert f.reliability[other] < 0.5 < f.reliability[preferred]
    agree = TrackingFilter()
    ests = feed(agree, 12, hue=(0.3, -0.2), nn=(0.32, -0.22))
    assert ests[-1].sources == ("hue", "nn") and agree.counts["disagreements"] == 0


def test_a_track_of_the_other_detector_alone_waits_for_the_preferred_one() -> None:
    """Hue alone on something the network, looking at the same frames, does not see (a red
    buoy) makes no valid track; once the network falls silent (dead, or not running) for
    ``solo_after_s``, hue tracks alone; when the network agrees, the track is valid at once."""
    p = FilterParams()
    f = TrackingFilter(p)
    for k in range(1, 21):
        f.heard_from("nn", k * CYCLE - 5 * MS)  # the network looked and found nothing
        f.add("hue", k * CYCLE - 5 * MS, 0.1, 0.0)
        est = f.step(k * CYCLE)
    assert not est.valid and "preferred" in est.reason
    silent = int(p.solo_after_s / 0.1) + 1
    ests = feed(f, silent, start=21, hue=(0.1, 0.0))  # the network stopped reporting
    assert not ests[0].valid and ests[-1].valid
    g = TrackingFilter(p)
    for k in range(1, 8):
        g.heard_from("nn", k * CYCLE - 5 * MS)
        g.add("hue", k * CYCLE - 5 * MS, 0.1, 0.0)
        g.add("nn", k * CYCLE - 5 * MS, 0.11, 0.01) if k == 7 else None
        est = g.step(k * CYCLE)
    assert est.valid and g.corroborated


def test_a_lone_network_track_at_middling_scores_waits_while_hue_looks() -> None:
    """The network alone on a look-alike (a red board) at 0.55 a frame, while hue looks at the
    same frames and sees nothing there, makes no valid track (``solo_min_score``); at 0.8 it
    does; with hue silent for ``solo_after_s`` it does at 0.55; once hue agrees, the scores
    before no longer count; 0 turns the rule off."""

    def run(
        score: float, *, hue_looks: bool = True, agree_at: int | None = None, bar: float = 0.6
    ) -> tuple[TrackingFilter, list[Estimate]]:
        f = TrackingFilter(FilterParams(solo_min_score=bar))
        ests = []
        for k in range(1, 31):
            t = k * CYCLE - 5 * MS
            if hue_looks:
                f.heard_from("hue", t)
            if agree_at is not None and k >= agree_at:
                f.add("hue", t, 0.2, -0.3)
            f.add("nn", t, 0.2, -0.3, score=score)
            ests.append(f.step(k * CYCLE))
        return f, ests

    _, ests = run(0.55)
    assert not any(e.valid for e in ests)
    assert "mean score 0.55" in ests[-1].reason
    assert all(e.valid for e in run(0.8)[1][10:])
    assert all(e.valid for e in run(0.55, hue_looks=False)[1][10:])
    g, ests = run(0.55, agree_at=15)
    assert not ests[13].valid and ests[-1].valid and g.corroborated
    assert all(e.valid for e in run(0.55, bar=0.0)[1][10:])


def test_a_track_of_the_other_detector_alone_yields_at_once_to_the_preferred_one() -> None:
    """Hue holds a buoy at -0.3 while the network sees nothing; then the network finds the cap at
    0.5 (hue does not): the track moves there at once instead of waiting out the regate cycles."""
    f = TrackingFilter()
    for k in range(1, 11):
        f.heard_from("nn", k * CYCLE - 5 * MS)
        f.add("hue", k * CYCLE - 5 * MS, -0.3, 0.0)
        f.step(k * CYCLE)
    f.heard_from("hue", 11 * CYCLE - 5 * MS)
    f.add("nn", 11 * CYCLE - 5 * MS, 0.5, 0.1)
    est = f.step(11 * CYCLE)
    assert est.ex_norm == pytest.approx(0.5) and f.counts["handovers"] == 1
    assert est.sources == ("nn",) and f.counts["regates"] == 0
    # a track the network built is not handed over: its outlier is gated, the track stays
    g = TrackingFilter()
    for k in range(1, 11):
        g.add("nn", k * CYCLE - 5 * MS, -0.3, 0.0)
        g.step(k * CYCLE)
    g.add("nn", 11 * CYCLE - 5 * MS, 0.5, 0.1)
    assert g.step(11 * CYCLE).ex_norm == pytest.approx(-0.3, abs=0.05)
    assert g.counts["handovers"] == 0


def test_a_track_the_preferred_detector_stopped_seeing_lapses_though_they_once_agreed() -> None:
    """Both detectors agree on the cap; it leaves the view and hue takes a red fender near
    where the track was: once the network (reporting, finding nothing) has not seen the track
    for ``preferred_lapse_cycles``, it is not valid; the lapse counts no longer once the network
    sees it again."""
    p = FilterParams()
    f = TrackingFilter(p)
    for k in range(1, 11):
        f.add("hue", k * CYCLE - 5 * MS, 0.5, 0.0)
        f.add("nn", k * CYCLE - 5 * MS, 0.51, 0.0)
        est = f.step(k * CYCLE)
    assert est.valid and f.corroborated
    lapse = []
    for k in range(11, 11 + p.preferred_lapse_cycles + 3):
        f.heard_from("nn", k * CYCLE - 5 * MS)
        f.add("hue", k * CYCLE - 5 * MS, 0.6, -0.1)  # the fender, inside the gate
        lapse.append(f.step(k * CYCLE))
    assert all(e.valid for e in lapse[: p.preferred_lapse_cycles])
    assert not lapse[-1].valid and "preferred detector (nn)" in lapse[-1].reason
    k = 11 + p.preferred_lapse_cycles + 3
    f.add("hue", k * CYCLE - 5 * MS, 0.6, -0.1)
    f.add("nn", k * CYCLE - 5 * MS, 0.61, -0.1)
    assert f.step(k * CYCLE).valid
    # the network silent (stopped, crashed, starved): no evidence that it does not see the
    # track, so hue keeps it; after ``solo_after_s`` hue holds it alone anyway (to stop 56 the
    # track lapsed in between, from the sixth cycle to the twentieth)
    g = TrackingFilter(p)
    for k in range(1, 11):
        g.add("hue", k * CYCLE - 5 * MS, 0.5, 0.0)
        g.add("nn", k * CYCLE - 5 * MS, 0.51, 0.0)
        g.step(k * CYCLE)
    ests = feed(g, int(p.solo_after_s / 0.1) + 2, start=11, hue=(0.5, 0.0))
    assert all(e.valid for e in ests), [e.reason for e in ests]


def test_a_network_that_looks_at_few_frames_does_not_lapse_a_track_it_sees() -> None:
    # a loaded onboard computer: the network answers one frame in eight (its loop takes the
    # latest frame), and finds the cap in each; hue answers every frame
    p = FilterParams()
    f = TrackingFilter(p)
    ests = []
    for k in range(1, 60):
        f.add("hue", k * CYCLE - 5 * MS, 0.5, 0.0)
        if k % 8 == 1:
            f.add("nn", k * CYCLE - 5 * MS, 0.51, 0.0)
        ests.append(f.step(k * CYCLE))
    valid = [e.valid for e in ests]
    assert all(valid[10:]), [e.reason for e in ests if not e.valid]


def test_a_network_too_late_to_be_fused_does_not_hold_hues_track_invalid_for_ever() -> None:
    # starved of the CPU, the network's answers come 1.5 s after their frames, beyond the
    # replay window: none of them can be fused. It is as good as silent, so after
    # ``solo_after_s`` the hue detector holds the track alone (to stop 56 the network counted as
    # listening and the track waited for its corroboration for ever: "seen by one detector
    # alone while the preferred one sees nothing there")
    p = FilterParams()
    f = TrackingFilter(p)
    lag = 15  # cycles
    ests = []
    for k in range(1, 80):
        f.add("hue", k * CYCLE - 5 * MS, 0.5, 0.0)
        if k > lag:
            f.add("nn", (k - lag) * CYCLE - 5 * MS, 0.51, 0.0)
        ests.append(f.step(k * CYCLE))
    assert f.counts["discarded_too_late"] > 0
    first = next(i for i, e in enumerate(ests) if e.valid)
    assert first * 0.1 <= p.solo_after_s + 1.0, [e.reason for e in ests[:first]]
    assert all(e.valid for e in ests[first:]), [e.reason for e in ests[first:]]


def test_an_outlier_is_gated_and_the_track_stays() -> None:
    f = TrackingFilter()
    feed(f, 10, hue=(0.1, 0.0))
    before = f.latest()
    est = feed(f, 1, start=11, hue=(0.9, 0.8))[0]  # a red buoy far off, for one frame
    assert f.counts["gated"] == 1 and f.counts["regates"] == 0
    assert est.ex_norm == pytest.approx(before.ex_norm, abs=0.02)
    assert est.sources == ()


def test_a_target_that_stays_elsewhere_is_reacquired_after_the_regate_cycles() -> None:
    p = FilterParams()
    f = TrackingFilter(p)
    feed(f, 10, hue=(0.1, 0.0))
    ests = feed(f, p.regate_cycles + 1, start=11, hue=(-0.6, -0.5))
    assert f.counts["regates"] == 1
    assert ests[-1].ex_norm == pytest.approx(-0.6, abs=0.02)
    assert not ests[-1].valid  # re-acquired: it must be confirmed again
    ests = feed(f, 8, start=20, hue=(-0.6, -0.5))
    assert ests[-1].valid and ests[-1].ex_norm == pytest.approx(-0.6, abs=0.02)


def test_a_track_is_not_valid_after_max_coast_cycles_without_a_detection() -> None:
    p = FilterParams()
    f = TrackingFilter(p)
    feed(f, 8, hue=(0.1, 0.0))
    ests = [f.step(k * CYCLE) for k in range(9, 9 + p.max_coast_cycles + 1)]
    assert all(e.valid for e in ests[: p.max_coast_cycles])
    assert not ests[-1].valid and "no detection" in ests[-1].reason
    assert f.initialised  # coasting: the state is kept until the discontinuation flush
    est = feed(f, 1, start=30, hue=(0.1, 0.0))[0]
    assert est.valid


def test_fusion_leaves_scipy_stats_out_until_a_likelihood_is_asked_for() -> None:
    """filterpy imports scipy.stats (~40 MiB resident) for likelihoods fusion never reads."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from swarmdock.services.fusion.filter import TrackingFilter\n"
        "import filterpy.kalman\n"
        "assert 'scipy.stats' not in sys.modules, 'scipy.stats imported'\n"
        "from filterpy.stats import logpdf, gaussian\n"
        "assert abs(logpdf(1.0, 0.0, 1.0) + 1.4189385) < 1e-6\n"
        "assert abs(gaussian(0.0, 0.0, 1.0) - 0.3989423) < 1e-6\n"
        "assert 'scipy.stats' in sys.modules\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr


# -- the IMU's sign check, live ----------------------------------------------------------------


def _held_amussel_check(holding: list[int], pan_rad: float) -> tuple[dict[str, object], int]:
    """The service's cycler (the twin's camera) while the aPad turns at 0.3 rad/s and pitches
    with the waves, and the camera, panned to ``pan_rad``, sees an aMussel that stays put in
    the image: one held at the dock it faces moves with the aPad. The IMU is as logged."""
    from swarmdock.services.fusion.config import FusionSettings, make_cycler

    cycler = make_cycler(FusionSettings())
    cycler.pan(pan_rad)
    cycler.docks_holding(holding)
    for k in range(400):  # 8 s of IMU at 50 Hz
        t_ns = k * 20_000_000
        cycler.imu(t_ns, roll_rad=0.0, pitch_rad=0.03 * np.sin(k / 12), yaw_rate_radps=0.3)
    for k in range(1, 70):  # 10 frames/s of a cap that does not move in the image
        cycler.detection(_det("hue", k / 10, ex=0.05), now_ns=int(k / 10 * 1e9) + 5_000_000)
        cycler.due(int(k / 10 * 1e9) + 6_000_000)
        cycler.check_imu()
    assert cycler.imu_signs is not None
    return cycler.imu_signs.report(fresh=True), cycler.imu_check_held


def test_an_amussel_held_at_the_dock_the_camera_faces_is_no_test_of_the_imu() -> None:
    from swarmdock.services.fusion.imu_signs import is_bad

    # a free cap that stayed put while the IMU says the aPad turned: the IMU is to blame
    free, held_count = _held_amussel_check([], 0.0)
    assert is_bad(str(free["kind"])), free
    assert held_count == 0
    # the camera faces dock 1 (pi/2), whose latch holds an aMussel: its detections are left out
    held, held_count = _held_amussel_check([1], math.pi / 2 + 0.1)
    assert held["kind"] == "too few frames" and held_count == 69, held
    # an aMussel held at another dock is out of this camera's view: the check goes on
    other, held_count = _held_amussel_check([3], math.pi / 2)
    assert is_bad(str(other["kind"])) and held_count == 0, other


def test_the_service_logs_a_bad_verdict_once_not_each_time_its_figures_change() -> None:
    from swarmdock.services.fusion.imu_signs import VerdictNews

    def report(kind: str, verdict: str) -> dict[str, object]:
        return {"kind": kind, "verdict": verdict}

    news = VerdictNews()
    assert news.update(report("too few frames", "too few frames")) is None
    assert news.update(report("ok", "ok")) is None  # nothing was wrong before
    first = news.update(report("unexplained", "the IMU's log does not explain (0.50 px)"))
    assert first == (
        True,
        "IMU check: the IMU's log does not explain (0.50 px) (fix the board's signs: README)",
    )
    # judged again with other figures: the same kind, nothing new to say
    assert news.update(report("unexplained", "the IMU's log does not explain (0.52 px)")) is None
    turned = news.update(report("turned: roll", "the IMU's roll looks turned: 3 px"))
    assert turned is not None and turned[0] and "roll looks turned" in turned[1]
    again = news.update(report("ok", "ok"))
    assert again == (False, "IMU check: ok again")
