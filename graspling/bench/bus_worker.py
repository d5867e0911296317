"""One end of a `graspling bench bus` measurement, run as its own process.

    python -m graspling.bench.bus_worker ROLE COUNT [--first IMPL] [--mode M] [--connect E] [--listen E]

ROLE: frames-pub, frames-sub, rpc-server, rpc-client. Each end holds both implementations, graspling
(typed messages through :class:`Bus`) and bare zenoh-python, on two keys, and the sending end
alternates between them: frames in blocks of BLOCK_FRAMES, rpc calls one by one. A load burst on a
shared machine then hits both alike, and a frame ratio can be taken between blocks adjacent in time.
A receiving end prints ``ready`` once declared; every end prints one JSON line with its result at the
end.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import struct
import sys
import threading
import time
import traceback
from typing import Any

import numpy as np
import zenoh

from graspling.shared import keys
from graspling.shared import messages as m
from graspling.shared.bus import Bus, BusConfig, open_session

NAMESPACE = "bench"
IMPLS = ("graspling", "bare")
FRAME_KEY = keys.BENCH_FRAMES.under(NAMESPACE) + "/bare"  # bare zenoh's frames: a key of its own
ECHO_KEY = keys.BENCH_ECHO.under(NAMESPACE) + "/bare"
ECHO_FILLER = b"x" * 34  # makes the encoded Echo request 64 bytes
BLOCK_FRAMES = 25  # frames sent in a row by one implementation before the other takes over
WARM_FRAMES = 3  # arrivals at the start of a block that still reflect the other's frames in flight


def percentile(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values), q)) if values else float("nan")


def _matching(publisher: zenoh.Publisher) -> bool:
    """Whether a bare zenoh publisher has subscribers: its matching_status is a MatchingStatus."""
    return bool(publisher.matching_status.matching)  # type: ignore[attr-defined]  # zenoh's stub says bool


def frames_pub(session: zenoh.Session, count: int, first: str) -> dict[str, Any]:
    """Send ``count`` frames with each implementation, alternating blocks of BLOCK_FRAMES."""
    frame = np.random.default_rng(0).random((480, 640, 3), dtype=np.float32)
    publisher = Bus(session, NAMESPACE, owns_session=False).publisher(keys.BENCH_FRAMES)
    bare = session.declare_publisher(
        FRAME_KEY,
        congestion_control=zenoh.CongestionControl.BLOCK,
        reliability=zenoh.Reliability.RELIABLE,
        priority=zenoh.Priority.DATA_HIGH,
    )
    while not (publisher.has_subscribers() and _matching(bare)):
        time.sleep(0.05)
    time.sleep(0.3)

    def put_graspling(seq: int) -> None:
        publisher.put(m.PointCloudFrame(stamp=time.time(), seq=seq, scene_seq=0, points=frame))

    def put_bare(seq: int) -> None:
        stamp = time.time()  # before the copy, as graspling's stamp is taken before encoding
        bare.put(frame.tobytes(), attachment=struct.pack("<dq", stamp, seq))

    puts = {"graspling": put_graspling, "bare": put_bare}
    order = (first, next(impl for impl in IMPLS if impl != first))
    sent = dict.fromkeys(IMPLS, 0)
    # wall time of each put: encode + zenoh taking the frame
    put_s: dict[str, list[float]] = {impl: [] for impl in IMPLS}
    block = 0
    while min(sent.values()) < count:
        impl = order[block % 2]
        for _ in range(min(BLOCK_FRAMES, count - sent[impl])):
            started = time.perf_counter()
            puts[impl](sent[impl])
            put_s[impl].append(time.perf_counter() - started)
            sent[impl] += 1
        block += 1
    time.sleep(0.5)  # let the last frames leave before the session closes
    return {"sent": sent, "put_p50_ms": {impl: percentile(put_s[impl], 50) * 1e3 for impl in IMPLS}}


def frames_sub(session: zenoh.Session, count: int, _first: str) -> dict[str, Any]:
    """Receive both implementations' frames; rates from the arrival gaps inside each block."""
    arrivals: dict[str, list[tuple[int, float]]] = {impl: [] for impl in IMPLS}  # (seq, arrival time)
    latencies: dict[str, list[float]] = {impl: [] for impl in IMPLS}
    done = threading.Event()

    def record(impl: str, seq: int, stamp: float) -> None:
        now = time.time()
        arrivals[impl].append((seq, now))
        latencies[impl].append(now - stamp)
        if all(len(arrivals[i]) >= count for i in IMPLS):
            done.set()

    Bus(session, NAMESPACE, owns_session=False).subscribe(
        keys.BENCH_FRAMES, lambda frame: record("graspling", frame.seq, frame.stamp)
    )

    def on_sample(sample: zenoh.Sample) -> None:
        # What any consumer must do: take the payload's bytes and view them as the array.
        np.frombuffer(sample.payload.to_bytes(), dtype=np.float32).reshape(480, 640, 3)
        assert sample.attachment is not None, "a bare frame without its stamp attachment"
        stamp, seq = struct.unpack("<dq", sample.attachment.to_bytes())
        record("bare", seq, stamp)

    session.declare_subscriber(FRAME_KEY, on_sample)
    print("ready", flush=True)
    done.wait(120)
    time.sleep(0.3)
    result: dict[str, Any] = {}
    for impl in IMPLS:
        blocks = _block_gaps(arrivals[impl])
        gaps, span = sum(g for g, _ in blocks.values()), sum(t for _, t in blocks.values())
        rate = gaps / span if span > 0 else 0.0
        result[impl] = {
            "received": len(arrivals[impl]),
            "msgs_per_s": rate,
            "mb_per_s": rate * 480 * 640 * 3 * 4 / 1e6,
            "p50_ms": percentile(latencies[impl], 50) * 1e3,
            "p99_ms": percentile(latencies[impl], 99) * 1e3,
            # by block number; 0 where a block has nothing to measure
            "block_rates": [
                blocks[b][0] / blocks[b][1] if b in blocks and blocks[b][1] > 0 else 0.0
                for b in range(-(-count // BLOCK_FRAMES))
            ],
        }
    return result


def _block_gaps(arrivals: list[tuple[int, float]]) -> dict[int, tuple[int, float]]:
    """Per block but the first: the gaps between consecutive arrivals past its first WARM_FRAMES
    (count, seconds)."""
    blocks: dict[int, tuple[int, float]] = {}
    for (seq_a, at_a), (seq_b, at_b) in zip(arrivals, arrivals[1:], strict=False):
        block = seq_a // BLOCK_FRAMES
        if block == 0:  # zenoh grows its buffers during the first frames (~10,000 page faults)
            continue
        if seq_b == seq_a + 1 and seq_b // BLOCK_FRAMES == block and seq_a % BLOCK_FRAMES >= WARM_FRAMES:
            gaps, span = blocks.get(block, (0, 0.0))
            blocks[block] = (gaps + 1, span + at_b - at_a)
    return blocks


def rpc_server(session: zenoh.Session, _count: int, _first: str) -> dict[str, Any]:
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    Bus(session, NAMESPACE, owns_session=False).serve(keys.BENCH_ECHO, lambda request: request)

    def echo(query: zenoh.Query) -> None:
        assert query.payload is not None, "a bare echo request without its payload"
        query.reply(ECHO_KEY, query.payload.to_bytes())

    session.declare_queryable(ECHO_KEY, echo, complete=True)
    print("ready", flush=True)
    stop.wait(300)
    return {}


def rpc_client(session: zenoh.Session, count: int, first: str) -> dict[str, Any]:
    """``count`` calls with each implementation, alternating call by call."""
    bus = Bus(session, NAMESPACE, owns_session=False)
    request = m.Echo(seq=0, data=ECHO_FILLER)
    raw = b"x" * 64

    def call_graspling() -> None:
        bus.call(keys.BENCH_ECHO, request)

    def call_bare() -> None:
        for reply in session.get(ECHO_KEY, payload=raw, timeout=5.0):
            assert reply.ok is not None, "the bare echo answered an error"
            reply.ok.payload.to_bytes()
            break

    calls = {"graspling": call_graspling, "bare": call_bare}
    order = (first, next(impl for impl in IMPLS if impl != first))
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:  # until the server is reachable
        try:
            for impl in order:
                calls[impl]()
            break
        except Exception:
            time.sleep(0.1)
    for _ in range(200):
        for impl in order:
            calls[impl]()
    latencies: dict[str, list[float]] = {impl: [] for impl in IMPLS}
    for index in range(count):
        for impl in order if index % 2 == 0 else order[::-1]:
            started = time.perf_counter()
            calls[impl]()
            latencies[impl].append(time.perf_counter() - started)
    return {
        impl: {
            "calls": count,
            "p50_us": percentile(latencies[impl], 50) * 1e6,
            "p99_us": percentile(latencies[impl], 99) * 1e6,
        }
        for impl in IMPLS
    }


ROLES = {"frames-pub": frames_pub, "frames-sub": frames_sub, "rpc-server": rpc_server, "rpc-client": rpc_client}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("role", choices=sorted(ROLES))
    parser.add_argument("count", type=int)
    parser.add_argument("--first", choices=IMPLS, default="graspling", help="which implementation starts")
    parser.add_argument("--mode", default="peer")
    parser.add_argument("--connect", action="append", default=[])
    parser.add_argument("--listen", action="append", default=[])
    args = parser.parse_args()
    session = open_session(BusConfig(mode=args.mode, connect=args.connect, listen=args.listen))
    try:
        result = ROLES[args.role](session, args.count, args.first)
    except Exception as error:
        traceback.print_exc()
        result = {"error": repr(error)}
    print(json.dumps(result), flush=True)
    sys.stderr.flush()
    os._exit(0)  # closing a session with undrained handlers can take seconds; the result is out


if __name__ == "__main__":
    main()
