"""Make the process-replay test recording: a few Kinect frames of catalog objects, as an MCAP file.

    python -m graspling.recording.make_test_recording          # tests/data/featurizer-replay.mcap + references
    python -m graspling.recording.make_test_recording --out r.mcap --objects soup_can,juice_box

No bus: icub-sim's world (``IcubSim``: the robot at home, its table, one catalog object placed as
``world/place`` places it) gives ``world/state`` and ``world/geometry``, and kinect-sim's sensor
(``build_sensor`` of its default config: its placement, its Kinect noise, its calibration error) renders
the frames and gives the ``tf/kinect/robot`` answer, as the two services do on the bus. Each object
stands at both stage-1 positions (``shared/workspace.py``), yaw 0, one frame each. The file follows
the layout of :mod:`graspling.recording.mcap_format` (zstd chunks), with fixed stamps, so the same
command writes the same bytes; the references are then computed by :mod:`.process_replay` (the
``--update`` of ``python -m graspling.recording.check``).

Size: a frame's 3.7 MB payload compresses to about 0.45 MB (most of a frame is the table and the robot,
and 60 % of its pixels have no return), so 4 objects x 2 positions = 8 frames make about 3.6 MB.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Iterator, Sequence
from dataclasses import fields
from pathlib import Path

from mcap.writer import CompressionType, Writer

import graspling
from graspling.shared import codec, keys, workspace
from graspling.shared import messages as m
from graspling.shared.codec import Message

DEFAULT_OUT = Path("tests/data/featurizer-replay.mcap")
# a cylinder, a box, a sphere and a mesh: every kind of surface the histograms tell apart
DEFAULT_OBJECTS = ("soup_can", "juice_box", "tennis_ball", "water_bottle")
FIRST_STAMP_S = 1_798_000_000.0  # s since the epoch: a fixed start, so the file is the same every time
FRAME_PERIOD_S = 1.0 / 30.0
NAMESPACE = keys.DEFAULT_NAMESPACE
MESSAGE_ENCODING = "graspling-msgpack"


def simulated_frames(
    objects: Sequence[str] = DEFAULT_OBJECTS,
) -> tuple[list[m.PointCloudFrame], m.Transform]:
    """One kinect-sim frame of each object at each stage-1 position, and kinect-sim's calibration;
    ValueError naming an object the catalog does not have."""
    from graspling.services.icub_sim.sim import IcubSim
    from graspling.services.icub_sim.world import WorldConfig
    from graspling.services.kinect_sim.service import Config as KinectConfig
    from graspling.services.kinect_sim.service import build_sensor

    sensor = build_sensor(KinectConfig())
    frames: list[m.PointCloudFrame] = []
    sim = IcubSim(WorldConfig(first_scene_seq=1))
    try:
        unknown = sorted(set(objects) - set(sim.catalog))
        if unknown:
            raise ValueError(f"no object {', '.join(unknown)} in the catalog; known: {', '.join(sim.catalog)}")
        for name in objects:
            for x, y in workspace.FIXED_POSITIONS:
                sim.place(m.PlaceRequest(object=name, x=x, y=y, yaw=0.0))
                sensor.on_world_state(sim.world_state(sim.snapshot(max_age_s=0.0), seq=len(frames) + 1))
                sensor.geometry_wanted()  # the sensor asks for the new object's shapes; they are handed over
                sensor.on_geometry(sim.geometry())
                made = sensor.next_frame(FIRST_STAMP_S + len(frames) * FRAME_PERIOD_S)
                assert made is not None, "kinect-sim had the state and the geometry and made no frame"
                frames.append(made[0])
    finally:
        sim.close()
    return frames, sensor.published_transform()


def schema_data(message_type: type[Message]) -> bytes:
    """The schema record's data: ``{"schema", "version", "fields"}`` as UTF-8 JSON."""
    names = [f.name for f in fields(message_type)]  # type: ignore[arg-type]  # a dataclass
    return json.dumps({"schema": message_type.SCHEMA, "version": message_type.VERSION, "fields": names}).encode()


def write_recording(path: Path, frames: Sequence[m.PointCloudFrame], transform: m.Transform) -> None:
    """``kinect/points`` frames and the ``tf/kinect/robot`` answer as a graspling MCAP recording."""
    recorded = [keys.KINECT_POINTS.path, keys.KINECT_TF.path]
    with path.open("wb") as stream:
        writer = Writer(stream, compression=CompressionType.ZSTD)
        writer.start(profile="graspling", library=f"graspling {graspling.__version__}")
        writer.add_metadata(
            "graspling",
            {
                "namespace": NAMESPACE,
                "contract_version": str(keys.CONTRACT_VERSION),
                "graspling_version": graspling.__version__,
                "recorded_keys": ",".join(recorded),
            },
        )
        points = _channel(writer, keys.KINECT_POINTS.path, m.PointCloudFrame, {"kind": "publication"})
        for sequence, frame in enumerate(frames):
            stamp_ns = round(frame.stamp * 1e9)
            writer.add_message(points, stamp_ns, codec.encode(frame), stamp_ns, sequence)
        request = codec.encode(m.Empty()).hex()
        tf = _channel(writer, keys.KINECT_TF.path, m.Transform, {"kind": "rpc-reply", "request": request})
        stamp_ns = round(frames[0].stamp * 1e9) if frames else 0
        writer.add_message(tf, stamp_ns, codec.encode(transform), stamp_ns, 0)
        writer.finish()  # type: ignore[no-untyped-call]  # mcap leaves it unannotated


def _channel(writer: Writer, topic: str, message_type: type[Message], metadata: dict[str, str]) -> int:
    schema = writer.register_schema(message_type.SCHEMA, MESSAGE_ENCODING, schema_data(message_type))
    metadata = {**metadata, "schema": message_type.SCHEMA, "schema_version": str(message_type.VERSION)}
    return writer.register_channel(topic, MESSAGE_ENCODING, schema, metadata)


def references_path(recording: Path) -> Path:
    """Where a recording's references live: ``NAME.references.json`` next to ``NAME.mcap``."""
    return recording.with_name(recording.name.removesuffix(".mcap") + ".references.json")


def _objects(text: str) -> Iterator[str]:
    return (name.strip() for name in text.split(",") if name.strip())


def main(argv: list[str] | None = None) -> int:
    """Write the recording and its references; print what was written."""
    from graspling.recording.process_replay import featurizer_config, references_of, replay, write_references

    parser = argparse.ArgumentParser(prog="python -m graspling.recording.make_test_recording", description=__doc__)
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"the MCAP file (default {DEFAULT_OUT})")
    parser.add_argument("--objects", default=",".join(DEFAULT_OBJECTS), help="catalog objects, comma-separated")
    args = parser.parse_args(argv)
    try:
        frames, transform = simulated_frames(list(_objects(args.objects)))
    except ValueError as error:
        parser.error(str(error))
    write_recording(args.out, frames, transform)
    config = featurizer_config()
    results = replay(frames, transform, config)
    failed = [result for result in results if result.values is None]
    write_references(references_path(args.out), references_of(results, config))
    size_mb = args.out.stat().st_size / 1e6
    print(f"{args.out}: {len(frames)} frames, {size_mb:.2f} MB; references {references_path(args.out)}")
    for result in failed:
        print(f"  frame {result.seq}: the featurizer failed: {result.error}")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
