"""`graspling experiment --record`: the run's bus traffic kept in ``<run folder>/bus.mcap``.

    graspling experiment --config quick --out runs/ci --record
    graspling experiment --record --record-cloud-every 10       # one kinect reading in ten (3 Hz)

The coordinator knows nothing of recording (a service never imports the command line's tools): this
command opens the run as ``graspling experiment`` does, starts one ``graspling record`` per robot beside
it as child processes on the run's bus, runs the experiment and stops the recorders at the end, which
close their files and write their reports into ``<run folder>/bus-record.json`` (one robot) or
``bus-sim1.mcap`` and ``bus-sim1-record.json`` … (``--sims N``: a replay stands in for one robot). The
recorder waits for the router the run starts itself. Clouds and depth images are decimated
(``--record-cloud-every N``, default ``DEFAULT_CLOUD_EVERY``: one reading a second) so a thesis run
stays under the size docs/record-replay.md states. Recording costs the run CPU: a subscriber to
kinect/points makes kinect-sim render at 30 Hz for the whole run, which it otherwise does only for
snapshots.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from graspling.recording.record import default_keys
from graspling.shared import keys
from graspling.shared.config import service_flags

DEFAULT_CLOUD_EVERY = 30  # one kinect reading a second: ~0.5 MB/s, see docs/record-replay.md
# every key `graspling record` takes by default but featurizer/object: a subscriber to it makes the
# featurizer featurize every frame for the whole run, and the trials keep the features they used anyway
RECORDED_KEYS = [key.path for key in default_keys() if key is not keys.FEATURES_STREAM]
RECORDING_NAME = "bus.mcap"
REPORT_NAME = "bus-record.json"
RECORDER_OPEN_TIMEOUT_S = 600.0  # s the recorder waits for the router the run starts (after its services' checks)
RECORDER_STOP_TIMEOUT_S = 60.0  # s for the recorder to write what it queued and close the file


def split_record_flags(argv: list[str]) -> tuple[argparse.Namespace, list[str]]:
    """(the --record flags, the experiment's own flags)."""
    parser = argparse.ArgumentParser(add_help=False)
    parser.add_argument("--record", action="store_true")
    parser.add_argument("--record-cloud-every", type=int, default=DEFAULT_CLOUD_EVERY)
    return parser.parse_known_args(argv)


def recording_path(folder: Path, robot: str | None = None) -> Path:
    """``bus.mcap`` (``bus-<robot>.mcap`` for one of several robots); a resumed run's later sessions get
    ``bus-2.mcap``, ``bus-3.mcap`` … (``bus-<robot>-2.mcap`` …)."""
    stem = "bus" if robot is None else f"bus-{robot}"
    path, session = folder / f"{stem}.mcap", 1
    while path.exists():
        session += 1
        path = folder / f"{stem}-{session}.mcap"
    return path


def report_path(folder: Path, robot: str | None = None) -> Path:
    """Where the recorder of ``robot`` (None: the only one) writes its report."""
    return folder / (REPORT_NAME if robot is None else f"bus-{robot}-record.json")


def robot_names(namespaces: list[str]) -> list[str | None]:
    """Each robot's name in the recordings' file names: none for a lone robot (``bus.mcap``), else the
    last part of its namespace (``graspling/sim2`` -> ``sim2``)."""
    return [None] if len(namespaces) == 1 else [namespace.rsplit("/", 1)[-1] for namespace in namespaces]


def log_path(folder: Path, robot: str | None = None) -> Path:
    """Where the recorder of ``robot`` (None: the only one) logs."""
    return folder / "logs" / ("recorder.log" if robot is None else f"recorder-{robot}.log")


def start_recorder(
    folder: Path, bus_flags: list[str], namespace: str, cloud_every: int, robot: str | None = None
) -> subprocess.Popen[bytes]:
    """``graspling record`` of every default key of ``namespace`` into the folder's recording of
    ``robot``, its report beside it."""
    out = recording_path(folder, robot)
    command = [sys.executable, "-m", "graspling", "record", *RECORDED_KEYS, "--out", str(out)]
    command += ["--cloud-every", str(cloud_every), "--open-timeout", str(RECORDER_OPEN_TIMEOUT_S), "--json"]
    command += ["--parent-pid", str(os.getpid())]
    command += [*bus_flags, "--ns", namespace]
    with open(report_path(folder, robot), "wb") as report, open(log_path(folder, robot), "ab") as log:
        # its own session: Ctrl-C at the terminal stops the run, and the run stops the recorder after it
        return subprocess.Popen(command, stdout=report, stderr=log, start_new_session=True)


def ask_to_stop(recorder: subprocess.Popen[bytes]) -> None:
    """SIGTERM, once: the recorder then closes its file and writes its report. A second one could come
    after it restored the default handler, and kill it before the report is out."""
    if recorder.poll() is None:
        recorder.send_signal(signal.SIGTERM)


def recorder_summary(recorder: subprocess.Popen[bytes], folder: Path, robot: str | None = None) -> str:
    """Wait for a recorder asked to stop (killed after ``RECORDER_STOP_TIMEOUT_S``) and give the one-line
    summary of its report."""
    try:
        recorder.wait(RECORDER_STOP_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        recorder.kill()
        recorder.wait(5)
    try:
        report = json.loads(report_path(folder, robot).read_text())
    except (OSError, ValueError):
        return f"the recorder exited with code {recorder.returncode}; see {log_path(folder, robot)}"
    if "error" in report:
        return f"recording failed: {report['error']}"
    return (
        f"{report['out']}: {report['samples']} samples on {report['keys']} keys, {report['dropped']} dropped "
        f"({report['file_bytes'] / 1e6:.1f} MB)"
    )


def main(argv: list[str] | None = None) -> int:
    """``graspling experiment [--record [--record-cloud-every N]] …``; without --record, the plain command."""
    from graspling.services.coordinator import service as coordinator

    flags, rest = split_record_flags(sys.argv[1:] if argv is None else argv)
    if not flags.record:
        return coordinator.main(rest)
    if flags.record_cloud_every < 1:
        raise SystemExit(f"--record-cloud-every must be >= 1, got {flags.record_cloud_every}")
    began = time.monotonic()
    run = coordinator.open_run(coordinator.build_parser().parse_args(rest), began)
    (run.folder / "logs").mkdir(parents=True, exist_ok=True)
    bus_flags = _without_namespace(service_flags(run.bus_config))
    robots = list(zip(robot_names(run.namespaces), run.namespaces, strict=True))
    recorders = [
        (robot, start_recorder(run.folder, bus_flags, namespace, flags.record_cloud_every, robot))
        for robot, namespace in robots
    ]
    try:
        return coordinator.run_experiment(run)
    finally:
        for _robot, recorder in recorders:  # each asked first: they close their files side by side
            ask_to_stop(recorder)
        for robot, recorder in recorders:
            summary = recorder_summary(recorder, run.folder, robot)
            print(f"graspling experiment: {summary}", file=sys.stderr, flush=True)


def _without_namespace(bus_flags: list[str]) -> list[str]:
    """The bus flags less ``--ns`` (each recorder is given its robot's namespace instead)."""
    kept: list[str] = []
    skip = False
    for flag in bus_flags:
        if skip:
            skip = False
            continue
        if flag == "--ns":
            skip = True
            continue
        kept.append(flag)
    return kept
