"""The live view in a real browser: headless Chromium (the system's) driven by Playwright.

With `graspling up` running, the page loads with no console error and its depth image changes as the scene
does; during `graspling experiment --config quick --view`, it shows the attempt count rising and the taxels
lit while a grasp holds. GRASPLING_VIEW_SCREENSHOT=docs/view.png keeps the experiment's screenshot.
"""

from __future__ import annotations

import io
import os
import shutil
import signal
import subprocess
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

from graspling.shared.bus import Bus, BusConfig
from graspling.shared.clients import WorldClient
from graspling.view.browser import find_chromium, launch
from tests.conftest import free_port, graspling_cmd, graspling_up, stop_process
from tests.system.test_up import always_on_services, bus_ls
from tests.waiting import wait_until

pytestmark = [pytest.mark.system, pytest.mark.timeout(900)]

if find_chromium() is None:
    pytest.skip("no Chromium on this machine (deploy/setup.sh installs Debian's chromium)", allow_module_level=True)

from playwright.sync_api import sync_playwright  # noqa: E402  (after the skip: a machine without it skips)


def _answers(url: str) -> bool:
    try:
        with urllib.request.urlopen(url, timeout=2.0) as answer:
            return bool(answer.status == 200)
    except OSError:
        return False


class Page:
    """A Playwright page that keeps every console error and uncaught exception."""

    def __init__(self, browser: Any, url: str) -> None:
        self.errors: list[str] = []
        self.page = browser.new_page(viewport={"width": 1400, "height": 1100})
        self.page.on("console", lambda msg: self.errors.append(msg.text) if msg.type == "error" else None)
        self.page.on("pageerror", lambda error: self.errors.append(f"uncaught: {error}"))
        self.page.goto(url)

    def number(self, selector: str) -> int:
        texts = self.page.locator(selector).all_text_contents()
        return max((int(t) for t in texts if t.strip().isdigit()), default=0)


@pytest.fixture
def browser() -> Iterator[Any]:
    with sync_playwright() as playwright:
        chromium = launch(playwright)
        yield chromium
        chromium.close()


def _image(png: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(float)


def test_the_page_shows_the_running_stack_and_follows_the_scene(tmp_path: Path, browser: Any) -> None:
    port = free_port()
    url = f"http://127.0.0.1:{port}/"
    with graspling_up(tmp_path) as (endpoint, up):
        view = subprocess.Popen(
            graspling_cmd("view", "--port", str(port), "--connect", endpoint),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        bus = None
        try:
            expected = sorted([*always_on_services(), "router"])
            wait_until(lambda: bus_ls(endpoint) == expected, 120, "the stack to be alive", 0.5, process=up)
            wait_until(lambda: _answers(url), 30, "the view to serve", 0.2, process=view)
            page = Page(browser, url)
            depth = page.page.locator("img.depth").first
            page.page.wait_for_function("() => document.querySelector('img.depth')?.naturalWidth > 0", timeout=30_000)
            first, first_depth = page.page.screenshot(), depth.screenshot()
            taken = time.monotonic()
            bus = Bus.open(BusConfig(connect=[endpoint]))
            WorldClient(bus).place("soup_can", -0.30, 0.10, 0.0)  # the scene changes: so must the picture
            wait_until(lambda: time.monotonic() - taken >= 4.0, 10, "4 s between the screenshots", 0.25)
            second, second_depth = page.page.screenshot(), depth.screenshot()
            for shot in (first, second):
                assert _image(shot).std() > 10, "a blank page"
            assert np.abs(_image(first_depth) - _image(second_depth)).mean() > 1.0, "the depth image did not change"
            assert page.number(".lit-count") == 0  # nothing touches the hand
            assert page.errors == [], page.errors
        finally:
            if bus is not None:
                bus.close()
            stop_process(view)


def test_the_page_follows_a_quick_experiment(tmp_path: Path, browser: Any) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    port = free_port()
    url = f"http://127.0.0.1:{port}/"
    command = ("experiment", "--config", "quick", "--view", str(port), "--connect", endpoint, "--no-progress")
    experiment = subprocess.Popen(
        graspling_cmd(*command, "--out", str(tmp_path / "run")),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )
    try:
        wait_until(lambda: _answers(url), 120, "the experiment's view to serve", 0.5, process=experiment)
        page = Page(browser, url)
        wait_until(lambda: page.number("#trials") >= 1, 300, "the page to count an attempt", 0.2, process=experiment)
        counted = page.number("#trials")
        wait_until(lambda: page.number("#trials") > counted, 300, "the count to rise", 0.2, process=experiment)
        wait_until(lambda: page.number(".lit-count") > 0, 300, "taxels lit during a grasp", 0.1, process=experiment)
        lit = page.page.screenshot()
        assert page.page.locator("#tallies tbody tr").count() >= 1  # the per-condition table fills in
        assert page.errors == [], page.errors
        keep = os.environ.get("GRASPLING_VIEW_SCREENSHOT")
        if keep:
            Path(keep).write_bytes(lit)
    finally:
        experiment.send_signal(signal.SIGINT)
        code = stop_process(experiment, 60)
        if experiment.stderr is not None:
            shutil.copyfileobj(experiment.stderr, open(tmp_path / "experiment.stderr", "w"))  # noqa: SIM115
    assert code in (0, 130)
