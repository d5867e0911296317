"""`graspling bench record`: what `graspling record` keeps of a running stack, and what recording costs it.

    graspling bench record --json                         # starts `graspling up` on a free port, own namespace
    graspling bench record --use-running --connect tcp/127.0.0.1:7561 --ns graspling-rec --seconds 10

Records ``kinect/points icub/right_arm/state world/state tf/kinect/robot`` for ``--seconds`` with the real
command while ``graspling bus hz kinect/points`` measures the camera's rate in the same window, then reads
the file back with the plain ``mcap`` reader (``mcap.reader.make_reader``), counting each channel. The
issue's bar, for 10 s: >= 270 clouds, >= 450 arm states, 0 dropped, and the camera still >= 30 Hz with
0 lost while it is recorded.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path
from typing import Any

from mcap.reader import make_reader

from graspling.bench.bus import free_port, stop_child
from graspling.shared import keys
from graspling.shared.bus import Bus, BusConfig

RECORDED = [keys.KINECT_POINTS.path, keys.ARM_STATE.path, keys.WORLD_STATE.path, keys.KINECT_TF.path]
STACK_TIMEOUT_S = 240.0  # s for `graspling up` to bring icub-sim and kinect-sim alive on a busy machine
HZ_MARGIN_S = 2.0  # bus hz starts after the recorder subscribed and ends before it stops


def _command(*args: str) -> list[str]:
    return [sys.executable, "-m", "graspling", *args]


def _wait_alive(endpoint: str, namespace: str, services: set[str], process: subprocess.Popen[bytes]) -> None:
    deadline = time.monotonic() + STACK_TIMEOUT_S
    with Bus.open(BusConfig(connect=[endpoint], namespace=namespace, open_timeout_s=30.0)) as bus:
        while time.monotonic() < deadline:
            if process.poll() is not None:
                raise SystemExit(f"graspling up exited with code {process.returncode}")
            if services <= {entry["service"] for entry in bus.alive(timeout_s=0.5)}:
                return
        raise SystemExit(f"{', '.join(sorted(services))} not alive within {STACK_TIMEOUT_S:g} s")


def read_back(path: Path) -> dict[str, int]:
    """Each channel's message count, read message by message with the plain mcap reader."""
    counts: Counter[str] = Counter()
    with open(path, "rb") as stream:
        for _schema, channel, _message in make_reader(stream).iter_messages():
            counts[channel.topic] += 1
    return dict(counts)


def measure(endpoint: str, namespace: str, seconds: float, out: Path) -> dict[str, Any]:
    """Record for ``seconds`` while bus hz watches kinect/points; the figures."""
    flags = ["--connect", endpoint, "--ns", namespace]
    recorder = subprocess.Popen(
        _command("record", *RECORDED, "--out", str(out), "--seconds", str(seconds), "--json", *flags),
        stdout=subprocess.PIPE,
        text=True,
    )
    hz = subprocess.run(
        _command("bus", "hz", keys.KINECT_POINTS.path, "--seconds", str(max(1.0, seconds - HZ_MARGIN_S)), "--json")
        + flags,
        capture_output=True,
        text=True,
        timeout=seconds + 120,
    )
    stdout, _ = recorder.communicate(timeout=seconds + 120)
    report = json.loads(stdout)
    rate = json.loads(hz.stdout)
    started = time.perf_counter()
    counts = read_back(out)
    per_key = report["per_key"]
    return {
        "figures": {
            "seconds": report["seconds"],
            "clouds": per_key[keys.KINECT_POINTS.path]["written"],
            "arm_states": per_key[keys.ARM_STATE.path]["written"],
            "world_states": per_key[keys.WORLD_STATE.path]["written"],
            "dropped": report["dropped"],
            "file_mb": round(report["file_bytes"] / 1e6, 1),
            "hz_while_recording": round(rate.get("rate_hz") or 0.0, 2),
            "hz_lost_while_recording": rate.get("dropped"),
            "read_back_s": round(time.perf_counter() - started, 2),
        },
        "read_back_counts": counts,
        "record_exit_code": recorder.returncode,
        "rpc_answers": report["rpc_answers"],
    }


def run_bench(seconds: float, use_running: bool, endpoint: str, namespace: str) -> dict[str, Any]:
    """Measure against a running stack, or against one started here for the purpose."""
    with tempfile.TemporaryDirectory(prefix="graspling-bench-record-") as folder:
        out = Path(folder) / "bench.mcap"
        if use_running:
            return measure(endpoint, namespace, seconds, out)
        endpoint, namespace = f"tcp/127.0.0.1:{free_port()}", "graspling-bench-record"
        up = subprocess.Popen(
            _command("up", "--connect", endpoint, "--ns", namespace, "--log-dir", str(Path(folder) / "logs")),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            env=dict(os.environ, PYTHONUNBUFFERED="1"),
        )
        try:
            _wait_alive(endpoint, namespace, {"icub-sim", "kinect-sim"}, up)
            return measure(endpoint, namespace, seconds, out)
        finally:
            stop_child(up, grace_s=30)


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``graspling bench record``."""
    parser = argparse.ArgumentParser(
        prog="graspling bench record", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seconds", type=float, default=10.0, help="s to record (default 10)")
    parser.add_argument("--use-running", action="store_true", help="measure the stack at --connect / --ns")
    parser.add_argument("--connect", default="tcp/127.0.0.1:7447", help="with --use-running: the router")
    parser.add_argument("--ns", default="graspling", help="with --use-running: the namespace")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    result = run_bench(args.seconds, args.use_running, args.connect, args.ns)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print("\n".join(f"{key}: {value}" for key, value in result["figures"].items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
