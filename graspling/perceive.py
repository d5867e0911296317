"""`graspling perceive`: Figure 5.1 / 5.2 analogues of the object on the table, from a live bus.

    graspling perceive --png runs/pictures
    graspling perceive --place soup_can --x -0.32 --y 0.12 --png runs/pictures

Optionally places an object first (world/place, simulation only), then takes a frame that shows that
scene (kinect/snapshot) and the camera-to-robot calibration (tf/kinect/robot), and writes the raw cloud,
the segmented object with its box, the normals, the curvature and shape-index colouring and the
feature histograms as PNGs.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from graspling.shared.bus import temporary_bus
from graspling.shared.clients import KinectClient, WorldClient
from graspling.shared.config import add_bus_arguments, bus_config_from
from graspling.shared.errors import CallFailed, RpcError


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="graspling perceive", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    add_bus_arguments(parser)
    parser.add_argument("--png", type=Path, required=True, help="folder for the pictures")
    parser.add_argument("--place", metavar="OBJECT", help="place this catalog object first (simulation)")
    parser.add_argument("--x", type=float, default=-0.32, help="m, robot frame, with --place")
    parser.add_argument("--y", type=float, default=0.12, help="m, robot frame, with --place")
    parser.add_argument("--yaw", type=float, default=0.0, help="rad, with --place")
    parser.add_argument(
        "--bbox-kind",
        choices=("visible", "completed"),
        default="visible",
        help="the box drawn: the visible points' min/max (thesis 5.1, the featurizer's default) or completed",
    )
    args = parser.parse_args(argv)
    from graspling.services.featurizer.errors import FeaturizerError
    from graspling.services.featurizer.featurizer import Featurizer, FeaturizerConfig
    from graspling.services.featurizer.pictures import write_pictures

    with temporary_bus(bus_config_from(args)) as bus:
        kinect = KinectClient(bus)
        try:
            scene = WorldClient(bus).place(args.place, args.x, args.y, args.yaw).scene_seq if args.place else 0
            frame = kinect.snapshot(min_scene_seq=scene, wait_s=5.0)
            transform = kinect.calibration()
        except (RpcError, CallFailed) as error:
            parser.exit(2, f"graspling perceive: {error}\n")
    try:
        featurizer = Featurizer(FeaturizerConfig(bbox_kind=args.bbox_kind))
        paths = write_pictures(frame.points, transform.matrix, args.png, featurizer=featurizer)
    except FeaturizerError as error:
        parser.exit(2, f"graspling perceive: {error}\n")
    for path in paths:
        print(path)
    return 0
