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


def test_the_skin_and_the_camera_follow_the_robot(served) -> None:
    robot, client = served
    skin = robot.publisher(keys.SKIN)
    points = np.full((480, 640, 3), np.nan, dtype=np.float32)
    points[200:280, 300:340] = (0.0, 0.0, 0.9)  # something 0.9 m in front of the camera
    asked: list[int] = []

    def snapshot(request: m.SnapshotRequest) -> m.PointCloudFrame:
        asked.append(request.min_scene_seq)
        return m.PointCloudFrame(time.time(), 1, 1, points)  # one frame, however often asked

    robot.serve(keys.KINECT_SNAPSHOT, snapshot)
    robot.serve(keys.KINECT_TF, lambda _request: m.Transform("kinect", "robot", 0.01, 1.0, np.eye(4)))

    def published_and_seen() -> bool:
        skin.put(_skin({3: 200, 100: 40}))
        taxels = client.get("/api/state").json()["taxels"]  # the first ask subscribes
        return taxels is not None and taxels[3] == 200

    wait_until(published_and_seen, 10, "the view to see the skin")
    taxels = client.get("/api/state").json()["taxels"]
    assert [slot for slot, value in enumerate(taxels) if value] == [3, 100]
    wait_until(lambda: client.get("/api/depth.png").status_code == 200, 10, "the depth image")
    png = client.get("/api/depth.png")
    assert png.headers["content-type"] == "image/png"
    assert Image.open(io.BytesIO(png.content)).size == (320, 240)
    cloud = client.get("/api/cloud")
    assert cloud.status_code == 200 and np.frombuffer(cloud.content[:8], "<u4").tolist() == [20 * 10, 0]
    seq = int(png.headers["x-frame-seq"])
    assert client.get("/api/depth.png", params={"after": seq}).status_code == 204  # nothing newer yet
    for _ in range(5):
        client.get("/api/depth.png")
    assert len(asked) <= 3  # the camera is asked at most twice a second, however often the page polls


def test_no_page_no_subscription(served) -> None:
    """The view costs the stack nothing while no page looks: it subscribes on the first ask, and gives
    the subscriptions up once pages stop asking."""
    _robot, client = served
    watched = client.app.state.watch.robots()["graspling"]
    assert not watched.subscribed
    client.get("/api/state")
    assert watched.subscribed and not watched.release_if_idle(idle_s=60.0)
    assert watched.release_if_idle(idle_s=0.0) and not watched.subscribed


def test_the_view_only_reads() -> None:
    """Its rpcs are the key table's non-acting ones, all asked through RobotWatch._ask, and nothing in the
    view declares a publisher, a server or a token."""
    assert all(not key.acts for key in CALLED_KEYS)
    assert all(key.kind == keys.Kind.PUB for key in READ_KEYS)
    called = set()
    for path in VIEW_PACKAGE.glob("*.py"):
        tree = ast.parse(path.read_text())
        for function in (n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)):
            for node in ast.walk(function):
                if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)):
                    continue
                if node.func.attr == "call" and function.name != "_ask":
                    raise AssertionError(f"{path.name}:{node.lineno}: an rpc called beside RobotWatch._ask")
                if node.func.attr == "_ask":
                    key = node.args[0]
                    assert isinstance(key, ast.Attribute), f"{path.name}:{node.lineno}: a key that is not keys.X"
                    called.add(key.attr)
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and node.attr in ("publisher", "serve", "declare_alive", "put"):
                raise AssertionError(f"{path.name} declares or sends something on the bus: {node.attr}")
    assert called == {name for name in dir(keys) if getattr(keys, name) in CALLED_KEYS}


def test_a_second_robot_is_found_under_the_namespace(served) -> None:
    robot, client = served
    robot.view("graspling/sim2").declare_alive("icub-sim", "0.1.0")
    watch = client.app.state.watch

    def found() -> bool:
        watch.refresh(timeout_s=0.5)
        return "graspling/sim2" in client.get("/api/robots").json()["robots"]

    wait_until(found, 10, "the view to find the robot of graspling/sim2")
    assert client.get("/api/state", params={"ns": "graspling/sim2"}).json()["namespace"] == "graspling/sim2"
