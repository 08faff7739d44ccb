"""The vehicle file: one TOML read by `swarmdock up` and by every service, per-service sections
checked by the services' own settings models; `up --real` refuses simulated drivers."""

from __future__ import annotations

from pathlib import Path

import pytest

from swarmdock.runtime import settings as settings_mod
from swarmdock.runtime.errors import SettingsError
from swarmdock.services.camera.config import CameraSettings
from swarmdock.services.hue.config import HueSettings
from swarmdock.tools import launcher
from swarmdock.tools import wiring as wiring_mod

VEHICLE = """
vehicle_id = "apad7"
log_level = "debug"

[services.camera]
driver = "video"
source = "/data/approach.mp4"
mounting = "ccw90"

[services.hue.params]
camera_tilt_rad = 0.21
"""


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "vehicle.toml"
    path.write_text(text)
    return path


def test_each_service_reads_the_shared_keys_and_its_own_section(tmp_path: Path) -> None:
    path = write(tmp_path, VEHICLE)
    cam = settings_mod.load(CameraSettings, file=path, environ={}, service="camera")
    assert (cam.vehicle_id, cam.log_level, cam.driver, cam.mounting.value) == (
        "apad7",
        "debug",
        "video",
        "ccw90",
    )
    hue = settings_mod.load(HueSettings, file=path, environ={}, service="hue")
    assert hue.vehicle_id == "apad7" and hue.params.camera_tilt_rad == 0.21
    assert hue.params.roi_mode == "horizon"  # untouched defaults stay
    # the command line still wins over the file
    cam = settings_mod.load(
        CameraSettings, file=path, environ={}, overrides={"mounting": "cw90"}, service="camera"
    )
    assert cam.mounting.value == "cw90"


def test_a_misspelt_key_is_named_with_its_file(tmp_path: Path) -> None:
    path = write(tmp_path, VEHICLE.replace("camera_tilt_rad", "camera_tilt_deg"))
    with pytest.raises(SettingsError, match=r"vehicle.toml.*params.camera_tilt_deg"):
        settings_mod.load(HueSettings, file=path, environ={}, service="hue")
    with pytest.raises(SettingsError, match="say which service"):
        settings_mod.load(HueSettings, file=path, environ={})


def test_the_vehicle_file_replaces_the_wirings_settings(tmp_path: Path) -> None:
    path = write(tmp_path, VEHICLE)
    stack = launcher.Stack(wiring_mod.load(wiring_mod.REAL_WIRING), config=path)
    argv = stack.command("camera")
    assert argv[argv.index("--config") + 1] == str(path)
    sets = [argv[i + 1] for i, a in enumerate(argv) if a == "--set"]
    assert not any(s.startswith(("source=", "driver=")) for s in sets)  # the file's win
    assert "pan_port=/dev/ttyUSB1" in sets  # what the file does not set still comes from wiring
    cam = launcher.effective_settings(stack, "camera")
    assert cam.source == "/data/approach.mp4" and cam.pan_driver == "serial"


def test_up_refuses_simulated_drivers_on_a_real_vehicle_and_bad_files(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = write(tmp_path, VEHICLE.replace('driver = "video"', 'driver = "sim"'))
    assert launcher.entry(["--real", "--config", str(path)]) == 2
    assert "camera: driver=sim on a real vehicle" in capsys.readouterr().err
    path = write(tmp_path, VEHICLE + "\n[services.sonar]\nrange_m = 3\n")
    assert launcher.entry(["--real", "--config", str(path)]) == 2
    assert "[services.sonar]: no such service" in capsys.readouterr().err
    path = write(tmp_path, VEHICLE.replace("camera_tilt_rad", "camera_tilt_deg"))
    assert launcher.entry(["--config", str(path)]) == 2
    assert "hue: invalid HueSettings" in capsys.readouterr().err
    path = write(tmp_path, 'vehicle_id = "apad7"\n')
    assert launcher.entry(["--config", str(path)]) == 2
    assert "not a vehicle file" in capsys.readouterr().err


def test_the_readmes_vehicle_file_is_valid(tmp_path: Path) -> None:
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    start = readme.index("```toml", readme.index("**One vehicle file.**"))
    block = readme[start + len("```toml") : readme.index("```", start + 7)]
    text = "\n".join(line.strip() for line in block.splitlines())
    path = write(tmp_path, text)
    stack = launcher.Stack(wiring_mod.load(wiring_mod.REAL_WIRING), config=path)
    assert launcher.check_vehicle(stack, real=True, allow_sim_drivers=False) == []
    assert launcher.effective_settings(stack, "camera").mounting.value == "ccw90"
