"""`graspling bench bus`: graspling's codec and helpers against bare zenoh-python, same run, same topology.

    graspling bench bus --json
    graspling bench bus --frames 400 --calls 3000 --rounds 3

Two workloads, each in two topologies (peer-to-peer; both ends as clients of a router process), each
measured with graspling (typed messages, validation, codec, Bus helpers) and with bare zenoh-python
(what a developer would write by hand: ``put(frame.tobytes())`` with the stamp in the attachment, and
``np.frombuffer(payload.to_bytes())`` on the other side; an inline queryable callback for the rpc):

- frames: 480x640x3 float32 point clouds (3.69 MB) published as fast as the bus takes them, reliable
  with blocking congestion control; msgs/s and MB/s at the subscriber, latency p50/p99, frames lost;
- rpc: a 64-byte request answered by an echo; latency p50/p99.

Every end runs in its own process, and each process holds both implementations on two keys: the sender
alternates, frames in blocks of 25 and rpc calls one by one, so a load burst hits both alike. Frame
figure: the median over adjacent block pairs of graspling's rate ÷ bare's; rpc figure: the median over
rounds of graspling's p50 ÷ bare's. Rounds alternate which implementation goes first. Workers keep freed
memory (glibc trim threshold) so neither side pays page faults caused by the other's allocations.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

FRAME_SHAPE = (480, 640, 3)
FRAME_BYTES = 480 * 640 * 3 * 4


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def stop_child(process: subprocess.Popen[Any], grace_s: float = 5.0) -> None:
    """SIGTERM a bench's child process, SIGKILL it if it is not gone after ``grace_s``."""
    process.terminate()
    try:
        process.wait(grace_s)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait(5)


def _worker(*args: str) -> list[str]:
    return [sys.executable, "-m", "graspling.bench.bus_worker", *args]


# glibc gives a freed 3.7 MB block back to the kernel when the heap's top grows past its trim threshold,
# and the next frame's allocation then faults ~900 fresh pages (2-4 ms, five times the copy). Which of
# two interleaved allocation patterns that hits changes from run to run (seen on both sides), so the
# workers keep freed memory: neither implementation's figure depends on the other's allocations.
ALLOCATOR_ENV = {"MALLOC_MMAP_THRESHOLD_": str(32 << 20), "MALLOC_TRIM_THRESHOLD_": str(256 << 20)}


def _spawn(args: list[str]) -> subprocess.Popen[str]:
    env = dict(os.environ, PYTHONUNBUFFERED="1", **ALLOCATOR_ENV)
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


def _read_json(process: subprocess.Popen[str], timeout_s: float) -> dict[str, Any]:
    try:
        out, err = process.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        process.kill()
        out, err = process.communicate()
        raise RuntimeError(f"bench worker timed out: {err[-2000:]}") from None
    for line in reversed(out.splitlines()):
        if line.startswith("{"):
            result: dict[str, Any] = json.loads(line)
            return result
    raise RuntimeError(f"bench worker gave no result (exit {process.returncode}): {err[-2000:]}")


def _wait_ready(process: subprocess.Popen[str], timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    assert process.stdout is not None
    while time.monotonic() < deadline:
        line = process.stdout.readline()
        if line.strip() == "ready":
            return
        if not line and process.poll() is not None:
            raise RuntimeError(f"bench worker died: {process.stderr.read() if process.stderr else ''}")
    raise RuntimeError("bench worker never became ready")


class Topology:
    """Endpoints for the two ends: p2p (the receiver listens) or router (a router process in between)."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.port = free_port()
        self.router: subprocess.Popen[str] | None = None

    def __enter__(self) -> Topology:
        if self.name == "router":
            self.router = _spawn([sys.executable, "-m", "graspling", "router", "--listen", self.endpoint])
            time.sleep(0.8)
        return self

    def __exit__(self, *exc: object) -> None:
        if self.router is not None:
            self.router.terminate()
            try:
                self.router.wait(5)
            except subprocess.TimeoutExpired:
                self.router.kill()

    @property
    def endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.port}"

    def receiver_args(self) -> list[str]:
        if self.name == "router":
            return ["--mode", "client", "--connect", self.endpoint]
        return ["--mode", "peer", "--listen", self.endpoint]

    def sender_args(self) -> list[str]:
        return ["--mode", "client" if self.name == "router" else "peer", "--connect", self.endpoint]


def measure_frames(topology: Topology, frames: int, first: str) -> dict[str, dict[str, Any]]:
    """One run of the frames workload: both implementations through the same two processes."""
    receiver = _spawn(_worker("frames-sub", str(frames), "--first", first, *topology.receiver_args()))
    try:
        _wait_ready(receiver)
        sender = _spawn(_worker("frames-pub", str(frames), "--first", first, *topology.sender_args()))
        sent = _read_json(sender, 180)
        received = _read_json(receiver, 60)
    finally:
        if receiver.poll() is None:
            receiver.kill()
    for impl in ("graspling", "bare"):
        received[impl]["sent"] = sent["sent"][impl]
        received[impl]["lost"] = sent["sent"][impl] - received[impl]["received"]
        received[impl]["put_p50_ms"] = sent["put_p50_ms"][impl]
    return received


def measure_rpc(topology: Topology, calls: int, first: str) -> dict[str, dict[str, Any]]:
    """One run of the rpc workload: both implementations through the same two processes."""
    server = _spawn(_worker("rpc-server", "0", *topology.receiver_args()))
    try:
        _wait_ready(server)
        client = _spawn(_worker("rpc-client", str(calls), "--first", first, *topology.sender_args()))
        result = _read_json(client, 180)
    finally:
        stop_child(server)
    return result


def run_bench(frames: int = 400, calls: int = 2000, rounds: int = 3) -> dict[str, Any]:
    """Measure both workloads in both topologies for both implementations; figures and raw rounds."""
    raw: dict[str, list[dict[str, Any]]] = {}
    ratios: dict[str, list[float]] = {}
    for topology_name in ("p2p", "router"):
        for round_index in range(rounds):
            first = ("graspling", "bare")[round_index % 2]
            with Topology(topology_name) as topology:
                frames_run = measure_frames(topology, frames, first)
                rpc_run = measure_rpc(topology, calls, first)
            for impl in ("graspling", "bare"):
                raw.setdefault(f"frames/{topology_name}/{impl}", []).append(frames_run[impl])
                raw.setdefault(f"rpc/{topology_name}/{impl}", []).append(rpc_run[impl])
            # A graspling block and the bare block after it were sent within a fraction of a second
            # of each other: their ratio is what the figure pools.
            ratios.setdefault(f"frames/{topology_name}", []).extend(
                g / b
                for g, b in zip(
                    frames_run["graspling"].pop("block_rates"), frames_run["bare"].pop("block_rates"), strict=False
                )
                if g > 0 and b > 0
            )
            ratios.setdefault(f"rpc/{topology_name}", []).append(
                rpc_run["graspling"]["p50_us"] / rpc_run["bare"]["p50_us"]
            )

    def median(name: str, field: str) -> float:
        return float(statistics.median(run[field] for run in raw[name]))

    table: dict[str, dict[str, float]] = {}
    for name in raw:
        if name.startswith("frames/"):
            table[name] = {
                "msgs_per_s": median(name, "msgs_per_s"),
                "mb_per_s": median(name, "mb_per_s"),
                "p50_ms": median(name, "p50_ms"),
                "p99_ms": median(name, "p99_ms"),
                "put_p50_ms": median(name, "put_p50_ms"),
                "lost": max(run["lost"] for run in raw[name]),
            }
        else:
            table[name] = {"p50_us": median(name, "p50_us"), "p99_us": median(name, "p99_us")}

    # Both implementations run side by side in the same processes. A frame ratio is the median over
    # every pair of adjacent blocks (graspling's, then bare's or the other way round), an rpc ratio the
    # median over rounds of the p50 ratio within the round: a load burst skews neither.
    figures = {
        "frame_ratio_p2p": statistics.median(ratios["frames/p2p"]),
        "frame_ratio_router": statistics.median(ratios["frames/router"]),
        "frame_hz_router": table["frames/router/graspling"]["msgs_per_s"],
        "frame_loss_router": int(table["frames/router/graspling"]["lost"]),
        "frame_loss_p2p": int(table["frames/p2p/graspling"]["lost"]),
        "rpc_p50_ratio": statistics.median(ratios["rpc/p2p"]),
        "rpc_p50_ratio_router": statistics.median(ratios["rpc/router"]),
    }
    return {
        "figures": {k: round(v, 3) if isinstance(v, float) else v for k, v in figures.items()},
        "table": table,
        "ratios": {k: [round(v, 3) for v in values] for k, values in ratios.items() if k.startswith("rpc/")},
        "frame_block_pairs": {k: len(values) for k, values in ratios.items() if k.startswith("frames/")},
        "frames": frames,
        "calls": calls,
        "rounds": rounds,
        "load_average": list(os.getloadavg()),
    }


def _text(result: dict[str, Any]) -> str:
    lines = [f"{'workload':<28} {'msgs/s':>9} {'MB/s':>8} {'p50':>10} {'p99':>10} {'lost':>5}"]
    for name, row in result["table"].items():
        if name.startswith("frames/"):
            lines.append(
                f"{name:<28} {row['msgs_per_s']:>9.0f} {row['mb_per_s']:>8.0f} {row['p50_ms']:>8.2f}ms"
                f" {row['p99_ms']:>8.2f}ms {row['lost']:>5.0f}"
            )
        else:
            lines.append(f"{name:<28} {'':>9} {'':>8} {row['p50_us']:>8.0f}us {row['p99_us']:>8.0f}us")
    lines.append("")
    lines += [f"{k}: {v}" for k, v in result["figures"].items()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="graspling bench bus", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--frames", type=int, default=400, help="frames per implementation and round")
    parser.add_argument("--calls", type=int, default=2000, help="rpc calls per measurement")
    parser.add_argument("--rounds", type=int, default=3, help="alternating rounds; figures are medians")
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--save", type=Path, help="also write the JSON result to this file")
    args = parser.parse_args(argv)
    result = run_bench(args.frames, args.calls, args.rounds)
    if args.save:
        args.save.write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2) if args.json else _text(result))
    return 0
