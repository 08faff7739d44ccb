"""The fault suite, run as a user would (`swarmdock faults --quick --json`): forged commands,
abort, a forged clock tick, killed services, oversized payloads and unauthenticated peers against
the running stack; and the full suite's bad-board case on its own."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from .conftest import heavy

KEYS = {
    "name",
    "runs",
    "passed",
    "max_stop_latency_s",
    "requests_lost",
    "double_claims",
    "records_lost",
    "records_duplicated",
}


@heavy  # a whole vehicle of processes, and stop latencies measured on it: never beside a fleet
@pytest.mark.timeout(300)
def test_the_quick_fault_suite_passes_every_case() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "swarmdock.tools", "faults", "--quick", "--json"],
        capture_output=True,
        text=True,
        timeout=240,
    )
    doc = json.loads(out.stdout)
    names = [c["name"] for c in doc["cases"]]
    assert {
        "future_stamped_command",
        "abort_wins",
        "imu_glitch",
        "kill_docking",
        "oversized_payloads",
        "unauthenticated_command",
    } <= set(names)
    for case in doc["cases"]:
        assert set(case) >= KEYS, case
        assert case["passed"], json.dumps(case)  # in full: pytest cuts a dict short
        if case["name"].startswith("kill_") or case["name"] == "abort_wins":
            assert case["max_stop_latency_s"] is not None and case["max_stop_latency_s"] <= 1.5
    assert "JPEG is 4000x3000, header says 480x640" in json.dumps(doc)
    assert out.returncode == 0 and doc["passed"]


@pytest.mark.timeout(120)
def test_the_charger_lives_through_a_dock_board_gone_wrong_in_every_way(tmp_path: Path) -> None:
    from swarmdock.tools.faults import BOARD_FAULTS, bad_board_case

    case = bad_board_case(tmp_path)
    assert case.passed, case.detail
    assert case.detail.count(": ok") == len(BOARD_FAULTS)
    assert "motion NaN IMU: ok" in case.detail
