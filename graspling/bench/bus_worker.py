"""One end of a `graspling bench bus` measurement, run as its own process.

    python -m graspling.bench.bus_worker ROLE IMPL COUNT [--mode M] [--connect E] [--listen E]

ROLE: frames-pub, frames-sub, rpc-server, rpc-client. IMPL: graspling or bare. Prints ``ready`` when
a receiving end is declared, and one JSON line with its result at the end.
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

import numpy as np
import zenoh

from graspling.shared import keys
from graspling.shared import messages as m
from graspling.shared.bus import Bus, BusConfig, open_session

NAMESPACE = "bench"
FRAME_KEY = keys.BENCH_FRAMES.under(NAMESPACE)
ECHO_KEY = keys.BENCH_ECHO.under(NAMESPACE)
ECHO_FILLER = b"x" * 34  # makes the encoded Echo request 64 bytes


def percentile(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values), q)) if values else float("nan")


def frames_pub(session: zenoh.Session, impl: str, count: int) -> dict[str, float]:
    frame = np.random.default_rng(0).random((480, 640, 3), dtype=np.float32)
    if impl == "graspling":
        publisher = Bus(session, NAMESPACE, owns_session=False).publisher(keys.BENCH_FRAMES)
        while not publisher.has_subscribers():
            time.sleep(0.05)
        time.sleep(0.3)
        for seq in range(count):
            publisher.put(m.PointCloudFrame(stamp=time.time(), seq=seq, scene_seq=0, points=frame))
    else:
        bare = session.declare_publisher(FRAME_KEY, congestion_control=zenoh.CongestionControl.BLOCK,
                                         reliability=zenoh.Reliability.RELIABLE,
                                         priority=zenoh.Priority.DATA_HIGH)
        while not bare.matching_status.matching:
            time.sleep(0.05)
        time.sleep(0.3)
        for seq in range(count):
            stamp = time.time()  # before the copy, as graspling's stamp is taken before encoding
            bare.put(frame.tobytes(), attachment=struct.pack("<dq", stamp, seq))
    time.sleep(0.5)  # let the last frames leave before the session closes
    return {"sent": count}


def frames_sub(session: zenoh.Session, impl: str, count: int) -> dict[str, float]:
    arrivals: list[float] = []
    latencies: list[float] = []
    done = threading.Event()

    def record(stamp: float) -> None:
        now = time.time()
        arrivals.append(now)
        latencies.append(now - stamp)
        if len(arrivals) >= count:
            done.set()

    if impl == "graspling":
        Bus(session, NAMESPACE, owns_session=False).subscribe(keys.BENCH_FRAMES, lambda frame: record(frame.stamp))
    else:
        def on_sample(sample: zenoh.Sample) -> None:
            np.frombuffer(sample.payload.to_bytes(), dtype=np.float32).reshape(480, 640, 3)
            stamp, _seq = struct.unpack("<dq", sample.attachment.to_bytes())  # type: ignore[union-attr]
            record(stamp)

        session.declare_subscriber(FRAME_KEY, on_sample)
    print("ready", flush=True)
    done.wait(90)
    time.sleep(0.3)
    n = len(arrivals)
    span = arrivals[-1] - arrivals[0] if n > 1 else float("nan")
    rate = (n - 1) / span if n > 1 else 0.0
    return {"received": n, "msgs_per_s": rate, "mb_per_s": rate * 480 * 640 * 3 * 4 / 1e6,
            "p50_ms": percentile(latencies, 50) * 1e3, "p99_ms": percentile(latencies, 99) * 1e3}


def rpc_server(session: zenoh.Session, impl: str, _count: int) -> dict[str, float]:
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    if impl == "graspling":
        Bus(session, NAMESPACE, owns_session=False).serve(keys.BENCH_ECHO, lambda request: request)
    else:
        session.declare_queryable(ECHO_KEY, lambda query: query.reply(ECHO_KEY, query.payload.to_bytes()),
                                  complete=True)
    print("ready", flush=True)
    stop.wait(300)
    return {}


def rpc_client(session: zenoh.Session, impl: str, count: int) -> dict[str, float]:
    latencies = []
    bus = Bus(session, NAMESPACE, owns_session=False)
    request = m.Echo(seq=0, data=ECHO_FILLER)
    raw = b"x" * 64

    def once() -> None:
        if impl == "graspling":
            bus.call(keys.BENCH_ECHO, request)
        else:
            for reply in session.get(ECHO_KEY, payload=raw, timeout=5.0):
                reply.ok.payload.to_bytes()  # type: ignore[union-attr]
                break

    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:  # until the server is reachable
        try:
            once()
            break
        except Exception:
            time.sleep(0.1)
    for _ in range(200):
        once()
    for _ in range(count):
        started = time.perf_counter()
        once()
        latencies.append(time.perf_counter() - started)
    return {"calls": count, "p50_us": percentile(latencies, 50) * 1e6, "p99_us": percentile(latencies, 99) * 1e6}


ROLES = {"frames-pub": frames_pub, "frames-sub": frames_sub, "rpc-server": rpc_server, "rpc-client": rpc_client}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("role", choices=sorted(ROLES))
    parser.add_argument("impl", choices=["graspling", "bare"])
    parser.add_argument("count", type=int)
    parser.add_argument("--mode", default="peer")
    parser.add_argument("--connect", action="append", default=[])
    parser.add_argument("--listen", action="append", default=[])
    args = parser.parse_args()
    session = open_session(BusConfig(mode=args.mode, connect=args.connect, listen=args.listen))
    try:
        result = ROLES[args.role](session, args.impl, args.count)
    except Exception as error:
        traceback.print_exc()
        result = {"error": repr(error)}
    print(json.dumps(result), flush=True)
    sys.stderr.flush()
    os._exit(0)  # closing a session with undrained handlers can take seconds; the result is out


if __name__ == "__main__":
    main()
