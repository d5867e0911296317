"""The view's server over a real bus: what the page polls follows what the robot publishes."""

from __future__ import annotations

import ast
import io
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from starlette.testclient import TestClient

from graspling.shared import keys
from graspling.shared import messages as m
from graspling.view import app as view_app
from graspling.view.watch import CALLED_KEYS, READ_KEYS, Watch
from tests.waiting import wait_until

VIEW_PACKAGE = Path(view_app.__file__).parent


@pytest.fixture
def served(peer_pair):
    robot, viewer = peer_pair
    watch = Watch(viewer)
    with TestClient(view_app.create_app(watch)) as client:
        yield robot, client


def _skin(lit: dict[int, int]) -> m.SkinFrame:
    taxels = np.zeros(192, dtype=np.uint8)
    for slot, value in lit.items():
        taxels[slot] = value
    return m.SkinFrame(time.time(), 1, taxels)


def test_the_page_and_its_libraries_are_served(served) -> None:
    _robot, client = served
    page = client.get("/")
    assert page.status_code == 200 and "/static/view.js" in page.text
    assert client.get("/static/view.js").status_code == 200
    for name, path in view_app.VENDOR.items():
        if path.is_file():  # deploy/setup.sh installs them; the browser test needs them
            assert client.get(f"/vendor/{name}").status_code == 200
    assert client.get("/vendor/elsewhere.js").status_code == 404
    assert client.get("/api/robots").json() == {"robots": ["graspling"]}


def test_nothing_published_yet_is_said_as_nothing(served) -> None:
    _robot, client = served
    state = client.get("/api/state").json()
    assert state["taxels"] is None and state["world"] is None and state["status"] is None
    assert client.get("/api/depth.png").status_code == 204
    assert client.get("/api/cloud").status_code == 204
    assert client.get("/api/state", params={"ns": "graspling/nobody"}).status_code == 404


def test_the_skin_and_the_depth_follow_the_robot(served) -> None:
    robot, client = served
    skin = robot.publisher(keys.SKIN)
    depth = robot.publisher(keys.KINECT_DEPTH)
    image = np.full((480, 640), 900, dtype=np.uint16)

    def published_and_seen() -> bool:
        skin.put(_skin({3: 200, 100: 40}))
        depth.put(m.DepthFrame(time.time(), 7, 1, 525.0, 525.0, 319.5, 239.5, image))
        taxels = client.get("/api/state").json()["taxels"]
        return taxels is not None and taxels[3] == 200

    wait_until(published_and_seen, 10, "the view to see the skin")
    taxels = client.get("/api/state").json()["taxels"]
    assert [slot for slot, value in enumerate(taxels) if value] == [3, 100]
    wait_until(lambda: client.get("/api/depth.png").status_code == 200, 10, "the depth image")
    png = client.get("/api/depth.png")
    assert png.headers["content-type"] == "image/png"
    assert Image.open(io.BytesIO(png.content)).size == (320, 240)


def test_the_view_only_reads() -> None:
    """Its rpcs are the key table's non-acting ones, and no module of the view calls any other."""
    assert all(not key.acts for key in CALLED_KEYS)
    assert all(key.kind == keys.Kind.PUB for key in READ_KEYS)
    called = set()
    for path in VIEW_PACKAGE.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "call":
                key = node.args[0]
                assert isinstance(key, ast.Attribute), f"{path.name}: a call whose key is not keys.<NAME>"
                called.add(key.attr)
            if isinstance(node, ast.Attribute) and node.attr in ("publisher", "serve", "declare_alive"):
                raise AssertionError(f"{path.name} declares something on the bus: {node.attr}")
    assert called == {name for name in dir(keys) if getattr(keys, name) in CALLED_KEYS}
