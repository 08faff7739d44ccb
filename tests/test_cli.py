from __future__ import annotations

import subprocess
import sys

import pytest

from swarmdock.tools.cli import COMMANDS, main


def test_help_lists_every_service_and_tool(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--help"]) == 0
    text = capsys.readouterr().out
    for name in COMMANDS:
        assert f"  {name} " in text


def test_unknown_command_is_an_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["frobnicate"]) == 2
    assert "unknown command 'frobnicate'" in capsys.readouterr().err


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_subcommand_explains_itself(name: str) -> None:
    out = subprocess.run(
        [sys.executable, "-m", "swarmdock.tools", name, "--help"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    assert "usage:" in out.stdout


def test_bad_settings_are_reported_before_starting() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "swarmdock.tools", "motion", "--set", "rate_hz=-3"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 2 and "rate_hz" in out.stderr
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "swarmdock.tools",
            "fusion",
            "--print-settings",
            "--set",
            "filter.discontinuation_s=2.5",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0 and '"discontinuation_s": 2.5' in out.stdout
