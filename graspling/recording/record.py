"""`graspling record`: the bus's samples into an MCAP file, without loss.

    graspling record --out all.mcap --seconds 30          # every publication of the contract + the rpc answers
    graspling record kinect/points icub/right_arm/state world/state tf/kinect/robot --out r.mcap --seconds 10
    graspling record --out r.mcap --connect tcp/127.0.0.1:7561 --ns graspling-rec --json

Ctrl-C or SIGTERM ends a recording without ``--seconds`` (the file is closed properly either way). The
layout is :mod:`graspling.recording.mcap_format`'s. zenoh's receive thread only copies each payload out
and queues it; a writer thread reads the stamps, counts gaps in ``seq``, converts the Foxglove mirrors
and hands everything to the MCAP writer, which compresses. A sample that finds the queue full (the
writer has fallen ``MAX_QUEUED_BYTES`` behind) is dropped and counted, as is every gap in a key's
``seq``; the command ends by saying how many.

Exit codes: 0 recorded with nothing dropped; 3 recorded, but samples were dropped; 1 nothing arrived;
2 bad input (an unknown key, an rpc that cannot be recorded, no bus, an unwritable --out).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import msgspec
import zenoh

from graspling.recording import foxglove_mirror
from graspling.recording.mcap_format import RecordingWriter
from graspling.recording.stopping import stop_on_signals
from graspling.shared import codec, keys
from graspling.shared import messages as m
from graspling.shared.bus import Bus, BusConfig, request_raw
from graspling.shared.config import add_bus_arguments, bus_config_from
from graspling.shared.errors import CallFailed, RpcError, error_document
from graspling.shared.keys import AnyKey, Kind
from graspling.shared.session import no_session_message

# the rpc answers a replay can give again: the calibration, its truth, the catalog, the geometry
RECORDED_RPCS: tuple[AnyKey, ...] = (keys.KINECT_TF, keys.KINECT_TF_TRUTH, keys.WORLD_OBJECTS, keys.WORLD_GEOMETRY)
FRAME_KEYS = (keys.KINECT_POINTS, keys.KINECT_DEPTH)  # the large frames --cloud-every decimates
MAX_QUEUED_BYTES = 768 * 1024 * 1024  # ~200 clouds, 7 s of frames: room for the disk's hiccups
FOXGLOVE_FRAME_EVERY = 6  # mirror one cloud and depth image in six (5 Hz): a mirror costs ~25 ms a frame
EXIT_OK, EXIT_NOTHING, EXIT_BAD_INPUT, EXIT_DROPPED = 0, 1, 2, 3
RPC_RETRY_S = 2.0  # s between attempts at an rpc answer whose service does not answer yet
OPEN_TIMEOUT_S = 3.0  # s to reach the router (the experiment's recorder waits longer: its router starts late)
PARENT_POLL_S = 0.5  # s between looks at --parent-pid


class _StampSeq(msgspec.Struct):
    """The two header fields the recorder reads from every payload; msgspec skips the rest unread."""

    stamp: float | None = None
    seq: int | None = None


_stamp_seq = msgspec.msgpack.Decoder(_StampSeq)


def default_keys() -> list[AnyKey]:
    """Every publication of the contract (but the benchmarks'), then the rpc answers a replay needs."""
    return [key for key in keys.ALL if key.kind is Kind.PUB and key.owner != "bench"] + list(RECORDED_RPCS)


def resolve_keys(paths: list[str]) -> list[AnyKey]:
    """The table entries of ``paths``; ValueError naming a path that is unknown or cannot be recorded."""
    resolved = []
    for path in paths:
        try:
            key = keys.by_path(path.strip("/"))
        except KeyError as error:
            raise ValueError(error.args[0]) from None
        if key.kind is Kind.RPC and key not in RECORDED_RPCS:
            recordable = ", ".join(k.path for k in RECORDED_RPCS)
            raise ValueError(f"{path} is an rpc a recording cannot answer; the recorded rpcs are {recordable}")
        if key.kind is Kind.LIVELINESS:
            raise ValueError(f"{path} is a liveliness token, not a publication")
        resolved.append(key)
    return resolved


@dataclass
class KeyCounts:
    """One key's samples: received by the subscriber, written, dropped (queue full, or a gap in seq)."""

    received: int = 0
    written: int = 0
    decimated: int = 0  # frames left out on purpose (--cloud-every)
    queue_drops: int = 0
    seq_gaps: int = 0
    last_seq: int | None = None


@dataclass
class RecordReport:
    """What a recording holds; ``as_json`` is what ``--json`` prints."""

    out: str
    namespace: str
    seconds: float = 0.0
    counts: dict[str, KeyCounts] = field(default_factory=dict)
    rpc_answers: dict[str, str] = field(default_factory=dict)  # key -> "recorded" or why not
    foxglove_messages: int = 0
    file_bytes: int = 0

    @property
    def samples(self) -> int:
        return sum(count.written for count in self.counts.values())

    @property
    def dropped(self) -> int:
        return sum(count.queue_drops + count.seq_gaps for count in self.counts.values())

    def as_json(self) -> dict[str, Any]:
        per_key = {
            path: {k: v for k, v in dataclasses.asdict(count).items() if k != "last_seq"}
            for path, count in self.counts.items()
        }
        return {
            "out": self.out,
            "namespace": self.namespace,
            "seconds": round(self.seconds, 3),
            "samples": self.samples,
            "keys": sum(1 for count in self.counts.values() if count.written),
            "dropped": self.dropped,
            "per_key": per_key,
            "rpc_answers": self.rpc_answers,
            "foxglove_messages": self.foxglove_messages,
            "file_bytes": self.file_bytes,
        }

    def as_text(self) -> str:
        lines = [
            f"  {path:<24} {c.written:>7} written  {c.queue_drops + c.seq_gaps:>4} dropped"
            + (f"  ({c.decimated} frames left out)" if c.decimated else "")
            for path, c in self.counts.items()
        ]
        lines += [f"  {path:<24} rpc answer {outcome}" for path, outcome in self.rpc_answers.items()]
        keys_written = sum(1 for count in self.counts.values() if count.written)
        lines.append(
            f"{self.out}: {self.samples} samples on {keys_written} keys, {self.dropped} dropped "
            f"in {self.seconds:.1f} s ({self.file_bytes / 1e6:.1f} MB)"
        )
        return "\n".join(lines)


class SampleQueue:
    """A FIFO between zenoh's receive threads and the writer, bounded by the bytes it holds."""

    def __init__(self, max_bytes: int = MAX_QUEUED_BYTES) -> None:
        self._items: deque[tuple[Any, ...]] = deque()
        self._condition = threading.Condition()
        self._bytes = 0
        self.max_bytes = max_bytes
        self.peak_bytes = 0

    def offer(self, item: tuple[Any, ...], size: int) -> bool:
        """Queue ``item`` unless that would pass the byte budget; False if it was refused."""
        with self._condition:
            if self._bytes + size > self.max_bytes:
                return False
            self._items.append((item, size))
            self._bytes += size
            self.peak_bytes = max(self.peak_bytes, self._bytes)
            self._condition.notify()
        return True

    def take(self, timeout_s: float) -> tuple[Any, ...] | None:
        """The oldest item, waiting up to ``timeout_s``; None if none came."""
        with self._condition:
            if not self._items and not self._condition.wait_for(lambda: bool(self._items), timeout_s):
                return None
            item, size = self._items.popleft()
            self._bytes -= size
            return cast(tuple[Any, ...], item)


class Recorder:
    """Subscribes to ``record_keys`` on ``bus`` and writes every sample through ``writer``.

    ``start()`` subscribes and fetches the rpc answers; ``stop()`` unsubscribes, drains the queue and
    closes the file. ``cloud_every`` keeps one kinect reading in N (``seq`` 1, N+1, …, clouds and depth
    alike); ``foxglove`` adds the mirrors. Missing rpc answers (their service not up yet) are asked for
    again every ``RPC_RETRY_S`` until they are recorded or the recording ends.
    """

    def __init__(
        self,
        bus: Bus,
        record_keys: list[AnyKey],
        writer: RecordingWriter,
        report: RecordReport,
        foxglove: bool = True,
        cloud_every: int = 1,
    ) -> None:
        self.bus, self.writer, self.report = bus, writer, report
        self.pub_keys = [key for key in record_keys if key.kind is Kind.PUB]
        self.rpc_keys = [key for key in record_keys if key.kind is Kind.RPC]
        self.foxglove, self.cloud_every = foxglove, max(1, cloud_every)
        self.queue = SampleQueue()
        self._subscriptions: list[Any] = []
        self._stop_writing = threading.Event()
        self._stop_asking = threading.Event()
        self._writer_thread = threading.Thread(target=self._write_all, name="mcap-writer", daemon=True)
        self._rpc_thread = threading.Thread(target=self._fetch_rpc_answers, name="rpc-answers", daemon=True)
        self._mirrored: dict[str, int] = {}
        self._started = 0.0
        for key in self.pub_keys:
            report.counts[key.path] = KeyCounts()

    def start(self) -> None:
        self._started = time.monotonic()
        self._writer_thread.start()
        for key in self.pub_keys:
            self._subscriptions.append(self.bus.subscribe_raw(key, self._on_sample_of(key)))
        self._rpc_thread.start()

    def _on_sample_of(self, key: AnyKey) -> Any:
        counts = self.report.counts[key.path]

        def on_sample(payload: bytes, arrived_ns: int) -> None:  # zenoh's thread: queue it, nothing more
            counts.received += 1
            if not self.queue.offer(("pub", key, payload, arrived_ns), len(payload)):
                counts.queue_drops += 1

        return on_sample

    def _fetch_rpc_answers(self) -> None:
        request = codec.encode(m.Empty())
        missing = list(self.rpc_keys)
        while missing:
            for key in list(missing):
                try:
                    reply = request_raw(self.bus.session, key, self.bus.namespace, request, timeout=key.timeout_s)
                except (RpcError, CallFailed) as error:
                    self.report.rpc_answers[key.path] = f"not recorded: {error}"
                    continue
                self.queue.offer(("rpc", key, request, reply, time.time_ns()), len(reply))
                self.report.rpc_answers[key.path] = "recorded"
                missing.remove(key)
            if self._stop_asking.wait(RPC_RETRY_S):
                return

    def _write_all(self) -> None:
        while True:
            item = self.queue.take(timeout_s=0.1)
            if item is None:
                if self._stop_writing.is_set():
                    return
                continue
            if item[0] == "rpc":
                _, key, request, reply, when_ns = item
                self.writer.add_rpc_reply(key, request, reply, when_ns)
            else:
                self._write_sample(*item[1:])

    def _write_sample(self, key: AnyKey, payload: bytes, arrived_ns: int) -> None:
        counts = self.report.counts[key.path]
        try:
            header = _stamp_seq.decode(payload)
        except msgspec.DecodeError:
            header = _StampSeq()  # a malformed sample is recorded as the bus carried it
        if header.seq is not None:
            if counts.last_seq is not None and header.seq > counts.last_seq + 1:
                counts.seq_gaps += header.seq - counts.last_seq - 1
            counts.last_seq = header.seq
        if key in FRAME_KEYS and self.cloud_every > 1:
            # by seq where there is one: kinect/points and kinect/depth keep the same readings
            index = header.seq - 1 if header.seq is not None else counts.written + counts.decimated
            if index % self.cloud_every:
                counts.decimated += 1
                return
        log_time_ns = int(header.stamp * 1e9) if header.stamp is not None and header.stamp > 0 else arrived_ns
        self.writer.add_publication(key, payload, log_time_ns)
        counts.written += 1
        if self.foxglove and key.path in foxglove_mirror.MIRRORED_TOPICS:
            self._write_mirror(key, payload, log_time_ns)

    def _write_mirror(self, key: AnyKey, payload: bytes, log_time_ns: int) -> None:
        seen = self._mirrored[key.path] = self._mirrored.get(key.path, 0) + 1
        if key is not keys.ARM_STATE and (seen - 1) % FOXGLOVE_FRAME_EVERY:
            return
        try:
            mirrored = foxglove_mirror.mirror(key, codec.decode(payload, key.message))  # type: ignore[arg-type]
        except codec.DecodeError:
            return
        if mirrored is not None:
            topic, schema, data = mirrored
            self.writer.add_foxglove(topic, schema, data, log_time_ns)
            self.report.foxglove_messages += 1

    def stop(self) -> None:
        """Unsubscribe, write what is queued, close the file."""
        for subscription in self._subscriptions:
            with contextlib.suppress(Exception):
                subscription.close()
        self.report.seconds = time.monotonic() - self._started
        self._stop_asking.set()
        self._rpc_thread.join(timeout=max(key.timeout_s for key in RECORDED_RPCS))
        self._stop_writing.set()
        self._writer_thread.join()
        self.writer.finish()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="graspling record", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("keys", nargs="*", metavar="KEY", help="key paths (default: every publication + rpc answers)")
    parser.add_argument("--out", required=True, metavar="FILE.mcap", help="the recording to write")
    parser.add_argument("--seconds", type=float, help="s to record (default: until Ctrl-C or SIGTERM)")
    parser.add_argument("--no-foxglove", action="store_true", help="no Foxglove mirrors of frames and joints")
    parser.add_argument(
        "--cloud-every",
        type=int,
        default=1,
        metavar="N",
        help="keep one kinect/points and kinect/depth reading in N (by seq)",
    )
    parser.add_argument("--open-timeout", type=float, default=OPEN_TIMEOUT_S, help="s to wait for the router")
    parser.add_argument("--parent-pid", type=int, help="end the recording when this process is gone")
    parser.add_argument("--json", action="store_true", help='the report as JSON alone on stdout ({"error": …})')
    add_bus_arguments(parser)
    return parser


def record(bus: Bus, args: argparse.Namespace, record_keys: list[AnyKey], stopping: threading.Event) -> RecordReport:
    """Record ``record_keys`` until ``args.seconds`` pass or ``stopping`` is set."""
    out = Path(args.out)
    report = RecordReport(out=str(out), namespace=bus.namespace)
    writer = RecordingWriter(out, bus.namespace, [key.path for key in record_keys])
    recorder = Recorder(bus, record_keys, writer, report, not args.no_foxglove, args.cloud_every)
    recorder.start()
    deadline = None if args.seconds is None else time.monotonic() + args.seconds
    parent = getattr(args, "parent_pid", None)
    try:
        while not stopping.is_set():
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                break
            if parent is not None and not _alive(parent):
                break  # the command that started this recorder is gone (killed): end the file properly
            stopping.wait(PARENT_POLL_S if left is None else min(left, PARENT_POLL_S))
    finally:
        recorder.stop()
    report.file_bytes = out.stat().st_size
    return report


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _fail(args: argparse.Namespace, reason: str, code: int = EXIT_BAD_INPUT) -> int:
    print(f"graspling record: {reason}", file=sys.stderr)
    if args.json:
        print(json.dumps(error_document("bad_input" if code == EXIT_BAD_INPUT else "failed", reason)))
    return code


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``graspling record``; see the module docstring for the exit codes."""
    args = build_parser().parse_args(argv)
    try:
        record_keys = resolve_keys(args.keys) if args.keys else default_keys()
    except ValueError as error:
        return _fail(args, str(error))
    out = Path(args.out)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.touch()
    except OSError as error:
        return _fail(args, f"cannot write {out}: {error.strerror or error}")
    config: BusConfig = dataclasses.replace(bus_config_from(args), open_timeout_s=args.open_timeout)
    stopping = threading.Event()
    with stop_on_signals(stopping):
        try:
            bus = Bus.open(config)
        except zenoh.ZError as error:
            out.unlink(missing_ok=True)
            return _fail(args, no_session_message(config, error))
        with bus:
            report = record(bus, args, record_keys, stopping)
    if args.json:
        print(json.dumps(report.as_json(), indent=2))
    else:
        print(report.as_text())
    if report.samples == 0:
        print("graspling record: no sample arrived (is anything publishing these keys?)", file=sys.stderr)
        return EXIT_NOTHING
    return EXIT_DROPPED if report.dropped else EXIT_OK


if __name__ == "__main__":
    raise SystemExit(main())
