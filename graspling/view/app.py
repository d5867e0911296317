"""The view's web app (Starlette, an ASGI app): the page, its scripts and what it polls.

    uvicorn's Server(Config(create_app(watch), host="127.0.0.1", port=8765)).run()   # graspling view does it

| path | answers |
|---|---|
| `/` | the page (static/index.html) |
| `/static/…` | the page's script and style |
| `/vendor/NAME` | the system's three.js, its OrbitControls and Chart.js (:data:`VENDOR`) |
| `/api/robots` | the robot namespaces watched |
| `/api/hand` | where each taxel is drawn |
| `/api/state?ns=` | the newest world poses, arm, skin, box and status (JSON) |
| `/api/depth.png?ns=&after=` | the depth image of the newest camera frame (204 while none newer than `after`) |
| `/api/cloud?ns=&after=` | the decimated cloud, object points apart (:func:`.scene.cloud_bytes`; 204 as above) |
| `/api/geometry?ns=` | the shapes of every body (204 while world/geometry does not answer) |

Every endpoint only reads; the handlers are plain functions, which Starlette runs in its thread pool, so
a slow rpc or a PNG encode never holds up the event loop.
"""

from __future__ import annotations

from pathlib import Path

from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, Response
from starlette.routing import Mount, Route
from starlette.staticfiles import StaticFiles

from graspling.view import scene
from graspling.view.watch import RobotWatch, Watch

STATIC = Path(__file__).parent / "static"
# Debian's packages of the two browser libraries (deploy/setup.sh installs them): served as they are
VENDOR = {
    "three.js": Path("/usr/share/javascript/three/three.min.js"),  # r111 (libjs-three)
    "orbit-controls.js": Path("/usr/share/javascript/three/examples/js/controls/OrbitControls.js"),
    "chart.js": Path("/usr/share/javascript/chart.js/chart.min.js"),  # 3.9 (libjs-chart.js)
}
NO_STORE = {"Cache-Control": "no-store"}


def missing_vendor() -> list[str]:
    """The browser libraries not found where Debian puts them (the view cannot draw without them)."""
    return [f"{name} ({path})" for name, path in VENDOR.items() if not path.is_file()]


def create_app(watch: Watch) -> Starlette:
    """The app serving ``watch``'s robots."""

    def robot(request: Request) -> RobotWatch | None:
        found = watch.robots().get(request.query_params.get("ns", watch.bus.namespace))
        if found is not None:
            found.touch()  # a page looks: subscribe (undone after a while without requests)
        return found

    def index(request: Request) -> Response:
        return FileResponse(STATIC / "index.html", headers=NO_STORE)

    def vendor(request: Request) -> Response:
        path = VENDOR.get(request.path_params["name"])
        if path is None or not path.is_file():
            return Response(status_code=404)
        return FileResponse(path, media_type="text/javascript")

    def robots(request: Request) -> Response:
        return JSONResponse({"robots": sorted(watch.robots())}, headers=NO_STORE)

    def hand(request: Request) -> Response:
        return JSONResponse({"taxels": scene.hand_map()})

    def state(request: Request) -> Response:
        found = robot(request)
        if found is None:
            return JSONResponse({"error": "no such robot namespace"}, status_code=404)
        return JSONResponse(found.state(), headers=NO_STORE)

    def after(request: Request) -> int | None:
        """``?after=SEQ``: the page has that frame already (an answer only for a newer one)."""
        text = request.query_params.get("after", "")
        return int(text) if text.lstrip("-").isdigit() else None

    def framed(answer: tuple[int, bytes] | None, media_type: str) -> Response:
        if answer is None:
            return Response(status_code=204)
        seq, body = answer
        return Response(body, media_type=media_type, headers={**NO_STORE, "X-Frame-Seq": str(seq)})

    def depth(request: Request) -> Response:
        found = robot(request)
        return framed(None if found is None else found.depth_png(after(request)), "image/png")

    def cloud(request: Request) -> Response:
        found = robot(request)
        return framed(None if found is None else found.cloud(after(request)), "application/octet-stream")

    def geometry(request: Request) -> Response:
        found = robot(request)
        shapes = None if found is None else found.geometry()
        if shapes is None:
            return Response(status_code=204)
        return Response(shapes, media_type="application/json", headers=NO_STORE)

    app = Starlette(
        routes=[
            Route("/", index),
            Route("/vendor/{name}", vendor),
            Route("/api/robots", robots),
            Route("/api/hand", hand),
            Route("/api/state", state),
            Route("/api/depth.png", depth),
            Route("/api/cloud", cloud),
            Route("/api/geometry", geometry),
            Mount("/static", StaticFiles(directory=STATIC), name="static"),
        ]
    )
    app.state.watch = watch
    return app
