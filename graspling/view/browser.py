"""A headless Chromium for the view's benchmark and tests: the system's browser, driven by Playwright.

    from playwright.sync_api import sync_playwright
    from graspling.view.browser import launch
    with sync_playwright() as playwright:
        browser = launch(playwright)
        page = browser.new_page()

Debian's ``chromium`` package (deploy/setup.sh installs it) is used as it is, so nothing is downloaded;
WebGL runs on SwiftShader, Chromium's software renderer, since the machines have no GPU.
"""

from __future__ import annotations

import os
import shutil
from typing import Any

CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome")
ARGS = (
    "--no-sandbox",  # containers and CI runners without user namespaces
    "--use-angle=swiftshader",  # WebGL without a GPU
    "--enable-unsafe-swiftshader",
    "--ignore-gpu-blocklist",
)


def find_chromium() -> str | None:
    """The system's Chromium (``GRASPLING_CHROMIUM`` names another), or None."""
    named = os.environ.get("GRASPLING_CHROMIUM")
    if named:
        return named if os.access(named, os.X_OK) else None
    for name in CHROMIUM_NAMES:
        found = shutil.which(name)
        if found:
            return found
    return None


def launch(playwright: Any) -> Any:
    """A headless Chromium browser; RuntimeError naming what to install when there is none."""
    chromium = find_chromium()
    if chromium is None:
        raise RuntimeError("no Chromium found (Debian's chromium package; deploy/setup.sh installs it)")
    return playwright.chromium.launch(executable_path=chromium, headless=True, args=list(ARGS))
