"""`graspling replay`: a recording published again on its keys, standing in for the sensor that made it.

    graspling replay r.mcap                               # once, with the recorded timing
    graspling replay r.mcap --loop --rate 2               # over and over, twice as fast
    graspling replay r.mcap --keys kinect/points kinect/depth --connect tcp/127.0.0.1:7561 --ns graspling-rec
    graspling replay --check tests/data/featurizer-replay.mcap --service featurizer   # process replay (see check.py)

Each sample goes out on its key with a fresh stamp (the wall-clock time it is due) and, on later passes
of ``--loop``, a ``seq`` that keeps counting (:mod:`.timeline`). Recorded rpc answers are given again
(``tf/kinect/robot``, ``world/objects`` …), ``kinect/snapshot`` is answered from the replayed clouds
(the newest with ``scene_seq`` >= N, waiting up to the request's timeout as kinect-sim does), and while
kinect/* is replayed the replay declares kinect-sim's liveliness token and answers every kinect-sim
rpc (an answer the recording lacks is a ``not_found`` error) and publishes ``kinect/depth`` (made from each
cloud when the recording lacks it: :mod:`.derived_depth`), so the featurizer, the CLI and
``graspling bus check --service kinect-sim`` work against it. A key whose owner is alive on the bus
is left to that service unless ``--keys`` names it: replaying beside a live icub-sim skips its keys.

Exit codes: 0 replayed (to the end, or until Ctrl-C / SIGTERM); 2 bad input (a missing or damaged
file, a --keys entry that is unknown or not in the recording, no bus, nothing left to replay).
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
import queue
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import zenoh

import graspling
from graspling.recording.derived_depth import DepthFromClouds
from graspling.recording.mcap_format import KIND_PUBLICATION, KIND_RPC_REPLY, Recording, RecordingError
from graspling.recording.stopping import stop_on_signals
from graspling.recording.timeline import Timeline
from graspling.services.kinect_sim.frames import FrameStore, StoreClosed, snapshot_request_problem
from graspling.shared import codec, keys
from graspling.shared import messages as m
from graspling.shared.bus import Bus
from graspling.shared.config import add_bus_arguments, bus_config_from
from graspling.shared.errors import BAD_REQUEST, NOT_FOUND, NOT_READY, TIMEOUT, RpcError, error_document
from graspling.shared.keys import AnyKey, Kind
from graspling.shared.session import no_session_message

EXIT_OK, EXIT_BAD_INPUT = 0, 2
REPLACEABLE = ("kinect-sim",)  # the services a replay can stand in for: sensors, whose output is all recorded
READ_AHEAD = 45  # decoded samples the reader keeps ready (1.5 s of clouds): the schedule never waits on a disk
OPEN_TIMEOUT_S = 3.0


class BadInput(Exception):
    """The command cannot replay what it was given; the message is the one line to print."""


@dataclass
class ReplayPlan:
    """What a replay publishes and answers, chosen from a recording and what is alive on the bus."""

    publications: list[AnyKey]
    rpc_replies: dict[str, tuple[bytes, bytes]]  # key path -> (request, reply payload), the last recorded
    replaced: list[str]  # services whose liveliness token the replay declares
    skipped: dict[str, str] = field(default_factory=dict)  # topic -> why not replayed


def make_plan(recording: Recording, wanted: list[str] | None, alive: set[str]) -> ReplayPlan:
    """Choose the keys to replay: ``wanted`` (all recorded ones when None) less those a live service owns."""
    topics = {
        topic: kind for topic, kind in recording.info.topics.items() if kind in (KIND_PUBLICATION, KIND_RPC_REPLY)
    }
    for path in wanted or []:
        if path not in topics:
            try:
                keys.by_path(path)
            except KeyError as error:
                raise BadInput(error.args[0]) from None
            raise BadInput(f"{path} is not in {recording.path} (it holds {', '.join(sorted(topics))})")
    plan = ReplayPlan([], {}, [])
    rpc_topics: list[str] = []
    for topic in sorted(topics):
        try:
            key = keys.by_path(topic)
        except KeyError:
            plan.skipped[topic] = "not in this contract's key table"
            continue
        if wanted is not None and topic not in wanted:
            continue
        if wanted is None and key.owner in alive:
            plan.skipped[topic] = f"{key.owner} is alive and serves it (name it in --keys to replay it anyway)"
            continue
        if key.kind is Kind.PUB:
            plan.publications.append(key)
        else:
            rpc_topics.append(topic)
    plan.replaced = [s for s in REPLACEABLE if any(key.owner == s for key in plan.publications)]
    for topic, kind in topics.items():  # a replaced service's recorded answers come with its streams
        recorded_answer = kind == KIND_RPC_REPLY and topic not in rpc_topics and topic not in plan.skipped
        if recorded_answer and keys.by_path(topic).owner in plan.replaced:
            rpc_topics.append(topic)
    if rpc_topics:
        for message in recording.messages(topics=rpc_topics):
            plan.rpc_replies[message.topic] = (message.request, message.payload)
    if not plan.publications and not plan.rpc_replies:
        raise BadInput(
            f"nothing to replay from {recording.path}: " + "; ".join(f"{t}: {w}" for t, w in plan.skipped.items())
        )
    return plan


@dataclass
class ReplayStats:
    published: dict[str, int] = field(default_factory=dict)
    malformed: int = 0
    passes: int = 0
    rpc_answered: int = 0
    started: float = field(default_factory=time.monotonic)

    def as_json(self, plan: ReplayPlan) -> dict[str, Any]:
        return {
            "samples": sum(self.published.values()),
            "keys": len(self.published),
            "published": self.published,
            "passes": self.passes,
            "malformed": self.malformed,
            "rpc_answers": sorted(plan.rpc_replies),
            "replaced": plan.replaced,
            "skipped": plan.skipped,
            "seconds": round(time.monotonic() - self.started, 3),
        }

    def as_text(self, plan: ReplayPlan) -> str:
        lines = [f"  skipped {topic}: {why}" for topic, why in plan.skipped.items()]
        lines.append(
            f"replayed {sum(self.published.values())} samples on {len(self.published)} keys in "
            f"{time.monotonic() - self.started:.1f} s ({self.passes} passes, {self.malformed} malformed)"
            + (f", standing in for {', '.join(plan.replaced)}" if plan.replaced else "")
        )
        return "\n".join(lines)


class Replayer:
    """Publishes a plan's samples on schedule and answers its rpcs; see the module docstring."""

    def __init__(self, bus: Bus, recording: Recording, plan: ReplayPlan, rate: float, loop: bool) -> None:
        self.bus, self.recording, self.plan, self.loop = bus, recording, plan, loop
        self.stats = ReplayStats()
        self.frames: FrameStore[m.PointCloudFrame] = FrameStore()
        self._publishers = {key.path: bus.publisher(key) for key in plan.publications}
        # a camera's stand-in publishes its depth image too: made from the clouds when not recorded
        self._depth: DepthFromClouds | None = None
        if keys.KINECT_POINTS in plan.publications and keys.KINECT_DEPTH not in plan.publications:
            self._depth = DepthFromClouds()
            self._publishers[keys.KINECT_DEPTH.path] = bus.publisher(keys.KINECT_DEPTH)
        self._samples: queue.Queue[tuple[int, AnyKey, int, Any] | None] = queue.Queue(READ_AHEAD)
        self._stopping = threading.Event()
        self._reader = threading.Thread(target=self._read, name="replay-reader", daemon=True)
        # the reader sets the start before it hands over the first sample, and the end and counts
        # after the first pass (before any sample of the second)
        self.timeline = Timeline(start_ns=0, end_ns=0, samples_per_key={}, rate=rate)
        self._serve_rpcs()

    def _serve_rpcs(self) -> None:
        served = set(self.plan.rpc_replies)
        for service in self.plan.replaced:
            served |= {key.path for key in keys.owned_by(service) if key.kind is Kind.RPC}
        for path in sorted(served):
            key = keys.by_path(path)
            handler = self._snapshot if key is keys.KINECT_SNAPSHOT else self._recorded_answer(key)
            self.bus.serve(key, handler)

    def _recorded_answer(self, key: AnyKey) -> Any:
        recorded = self.plan.rpc_replies.get(key.path)
        reply = codec.decode(recorded[1], key.reply) if recorded is not None else None  # type: ignore[arg-type]

        def answer(_request: Any) -> Any:
            if reply is None:
                raise RpcError(NOT_FOUND, f"{key.path} is not in the recording being replayed")
            self.stats.rpc_answered += 1
            return reply

        return answer

    def _snapshot(self, request: m.SnapshotRequest) -> m.PointCloudFrame:
        problem = snapshot_request_problem(request.min_scene_seq, request.timeout_s)
        if problem is not None:
            raise RpcError(BAD_REQUEST, *problem)
        try:
            frame = self.frames.wait_for(request.min_scene_seq, request.timeout_s)
        except StoreClosed:
            raise RpcError(NOT_READY, "the replay is stopping") from None
        if frame is None:
            newest = self.frames.newest()
            shown = "no frame yet" if newest is None else f"the newest replayed frame shows scene {newest.scene_seq}"
            raise RpcError(
                TIMEOUT, f"no frame of scene >= {request.min_scene_seq} within {request.timeout_s:g} s ({shown})"
            )
        self.stats.rpc_answered += 1
        return frame

    def _count_first_pass(self, index: int, topic: str, log_time_ns: int) -> None:
        timeline = self.timeline
        if index == 0:
            timeline.start_ns = timeline.end_ns = log_time_ns
        timeline.end_ns = max(timeline.end_ns, log_time_ns)
        timeline.samples_per_key[topic] = timeline.samples_per_key.get(topic, 0) + 1

    def _read(self) -> None:
        """Decode the samples pass after pass into the read-ahead queue; None when done."""
        topics = [key.path for key in self.plan.publications]
        pass_index = 0
        try:
            while not self._stopping.is_set() and topics:
                for index, message in enumerate(self.recording.messages(topics=topics)):
                    if pass_index == 0:
                        self._count_first_pass(index, message.topic, message.log_time_ns)
                    key = keys.by_path(message.topic)
                    try:
                        decoded = codec.decode(message.payload, key.message)  # type: ignore[arg-type]
                    except codec.DecodeError:
                        self.stats.malformed += 1
                        continue
                    while not self._stopping.is_set():
                        try:
                            self._samples.put((pass_index, key, message.log_time_ns, decoded), timeout=0.2)
                            break
                        except queue.Full:
                            continue
                    if self._stopping.is_set():
                        return
                pass_index += 1
                if not self.loop:
                    break
        except RecordingError as error:
            print(f"graspling replay: {error}", file=sys.stderr)
        finally:
            self._samples.put(None)

    def run(self, stopping: threading.Event, seconds: float | None = None) -> ReplayStats:
        """Publish until the recording ends (never, with loop), ``seconds`` pass or ``stopping`` is set."""
        for service in self.plan.replaced:  # after the publishers and servers: "alive" means "answers"
            self.bus.declare_alive(service, graspling.__version__)
        deadline = None if seconds is None else time.monotonic() + seconds
        self._reader.start()
        try:
            while not stopping.is_set() and (deadline is None or time.monotonic() < deadline):
                try:
                    item = self._samples.get(timeout=0.2)
                except queue.Empty:
                    continue
                if item is None:
                    break
                if not self.timeline.wall_start_s:
                    self.timeline.wall_start_s = time.time()
                self._publish(*item, stopping)
        finally:
            self._stopping.set()
            self.frames.close()
            self._reader.join(timeout=2.0)
        return self.stats

    def _publish(self, pass_index: int, key: AnyKey, log_time_ns: int, message: Any, stopping: threading.Event) -> None:
        due = self.timeline.due_s(pass_index, log_time_ns)
        wait = due - time.time()
        if wait > 0 and stopping.wait(wait):
            return
        changes = self.timeline.restamped(
            pass_index, key.path, log_time_ns, getattr(message, "stamp", None), getattr(message, "seq", None)
        )
        message = dataclasses.replace(message, **changes) if changes else message
        self._publishers[key.path].put(message)
        if key is keys.KINECT_POINTS:
            self.frames.put(message)
            depth = self._depth.frame(message) if self._depth is not None else None
            if depth is not None:
                self._publishers[keys.KINECT_DEPTH.path].put(depth)
                self.stats.published[keys.KINECT_DEPTH.path] = self.stats.published.get(keys.KINECT_DEPTH.path, 0) + 1
        self.stats.published[key.path] = self.stats.published.get(key.path, 0) + 1
        self.stats.passes = max(self.stats.passes, pass_index + 1)


def build_parser() -> argparse.ArgumentParser:
    """The ``graspling replay`` flags, ``--check``'s among them (process replay, :mod:`.check`)."""
    parser = argparse.ArgumentParser(
        prog="graspling replay", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("recording", nargs="?", metavar="FILE.mcap", help="the recording to publish")
    parser.add_argument("--keys", nargs="+", metavar="KEY", help="only these keys (comma- or space-separated)")
    parser.add_argument("--rate", type=float, default=1.0, help="speed: 2 replays twice as fast (default 1)")
    parser.add_argument("--loop", action="store_true", help="start again at the end, seq and stamps counting on")
    parser.add_argument("--seconds", type=float, help="stop after this many s (default: the end, or Ctrl-C)")
    parser.add_argument("--open-timeout", type=float, default=OPEN_TIMEOUT_S, help="s to wait for the router")
    parser.add_argument(
        "--check", metavar="FILE", help="process replay: run FILE's frames through --service, compare its features"
    )
    parser.add_argument("--service", default="featurizer", help="with --check: the service to check (featurizer)")
    parser.add_argument("--references", metavar="REF", help="with --check: the references JSON (NAME.references.json)")
    parser.add_argument("--update", action="store_true", help="with --check: write the references from this run")
    parser.add_argument("--json", action="store_true", help='the outcome as JSON alone on stdout ({"error": …})')
    add_bus_arguments(parser)
    return parser


def _fail(args: argparse.Namespace, reason: str) -> int:
    print(f"graspling replay: {reason}", file=sys.stderr)
    if args.json:
        print(json.dumps(error_document("bad_input", reason)))
    return EXIT_BAD_INPUT


def replay(args: argparse.Namespace) -> int:
    """Open the recording and the bus, make the plan, replay; see the module docstring for exit codes."""
    if not args.rate > 0:
        raise BadInput(f"--rate must be > 0, got {args.rate}")
    recording = Recording(args.recording)
    wanted = [path.strip("/") for item in args.keys for path in item.split(",") if path.strip()] if args.keys else None
    config = dataclasses.replace(bus_config_from(args), open_timeout_s=args.open_timeout)
    stopping = threading.Event()
    with stop_on_signals(stopping):
        try:
            bus = Bus.open(config)
        except zenoh.ZError as error:
            raise BadInput(no_session_message(config, error)) from None
        with bus:
            alive = {entry["service"] for entry in bus.alive(timeout_s=0.5)}
            plan = make_plan(recording, wanted, alive)
            replayer = Replayer(bus, recording, plan, args.rate, args.loop)
            stats = replayer.run(stopping, args.seconds)
    print(json.dumps(stats.as_json(plan), indent=2) if args.json else stats.as_text(plan))
    return EXIT_OK


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``graspling replay`` (and, with ``--check``, of process replay)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if any(arg == "--check" or arg.startswith("--check=") for arg in argv):
        # process replay (check.py) parses its own flags (--references, --update …); imported only when asked for
        check = importlib.import_module("graspling.recording.check")
        return int(check.main(argv) or 0)
    args = build_parser().parse_args(argv)
    if not args.recording:
        return _fail(args, "no recording given: graspling replay FILE.mcap (or --check FILE)")
    try:
        return replay(args)
    except (BadInput, RecordingError) as error:
        return _fail(args, str(error))


if __name__ == "__main__":
    raise SystemExit(main())
