"""Headless Chromium (Debian's package) driven over the DevTools protocol by playwright, for the
dashboard's web viewer: rerun 0.41 renders with WebGL only through SwiftShader, and a page is
judged by what its screenshot shows, polled with real waits until the viewer has drawn."""

from __future__ import annotations

import os
import shutil
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

CHROMIUM = "/usr/bin/chromium"
FLAGS = [
    "--no-sandbox",  # root in CI
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--ignore-gpu-blocklist",
    # this machine's network is closed: no background connections, no component updates
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]


def chromium_or_skip() -> str:
    """The browser's path; in CI (``CI`` set) its absence is a failure, not a skip."""
    if Path(CHROMIUM).is_file():
        return CHROMIUM
    if os.environ.get("CI"):
        pytest.fail(f"{CHROMIUM} missing: .ci/run installs Debian's chromium")
    pytest.skip(f"no {CHROMIUM} (apt-get install chromium)")


@contextmanager
def page(url: str, *, width: int = 1600, height: int = 1000) -> Iterator[Any]:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=chromium_or_skip(), args=FLAGS)
        try:
            tab = browser.new_page(viewport={"width": width, "height": height})
            tab.goto(url, wait_until="load", timeout=60_000)
            yield tab
        finally:
            browser.close()


def colour_pixels(img_bgr: np.ndarray, rgb: list[int], tol: int = 28) -> int:
    """How many pixels are within ``tol`` of ``rgb`` on every channel."""
    want = np.array(rgb[::-1], np.int16)
    return int(np.all(np.abs(img_bgr.astype(np.int16) - want) <= tol, axis=2).sum())


def shoot_until(
    tab: Any,
    path: Path,
    drawn: Callable[[np.ndarray], list[str]],
    timeout_s: float = 90.0,
    settle: bool = False,
) -> list[str]:
    """Screenshot every 2 s until ``drawn`` (what is still missing from the picture) is empty
    (and, with ``settle``, the page below its top bar is the same as in the shot before: a file
    fully loaded) or the time is up; the last shot stays at ``path`` (and is copied to
    $SWARMDOCK_SCREENSHOTS, which the README's pictures come from). Returns what was missing."""
    deadline = time.monotonic() + timeout_s
    before: np.ndarray | None = None
    while True:
        tab.screenshot(path=str(path))
        img = cv2.imread(str(path))
        missing = ["the screenshot is unreadable"] if img is None else drawn(img)
        if img is not None and settle and not missing:
            below_bar = img[img.shape[0] // 20 :]
            if before is None or not np.array_equal(before, below_bar):
                missing = ["the page still changing"]
            before = below_bar
        if not missing or time.monotonic() > deadline:
            break
        time.sleep(2.0)
    keep = os.environ.get("SWARMDOCK_SCREENSHOTS")
    if keep:
        Path(keep).mkdir(parents=True, exist_ok=True)
        shutil.copy(path, Path(keep) / path.name)
    return missing
