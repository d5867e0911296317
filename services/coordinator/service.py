"""coordinator on the bus: ``graspling experiment`` — the whole experiment, ending in a report.

    graspling experiment                               # thesis config, both styles -> runs/thesis-<time>/
    graspling experiment --config quick --out runs/ci  # small enough for CI
    graspling experiment --config large --style side --sims 2
    graspling experiment --resume runs/thesis-20270101-120000   # continue an interrupted run

It uses the services that are alive on the bus (``graspling up``, ``docker compose up``) and starts the
missing ones itself — the router too, when nothing listens on ``--connect`` — as supervised children
that are restarted if they die, logging into ``<run folder>/logs/``; it stops what it started at the end.
``--sims N`` runs N simulated robots (icub-sim, kinect-sim, featurizer, caregiver-sim under
``graspling/sim1`` … ``simN``; one learner under ``graspling``) and spreads the trials over them.

The run folder gets the learner's SQLite store (``trials.db``, when this command started the learner),
the coordinator's journal (``coordinator.sqlite``), ``metrics.json``, ``report.md`` and the PNG figures.
With ``--use-running`` nothing is started; where ``world/*`` is absent a person is asked at the terminal
to place each object, and where ``caregiver/correct`` is absent to move the hand (the hardware path).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from graspling.services.coordinator.analysis import metrics as analysis
from graspling.services.coordinator.analysis.report import write_report
from graspling.services.coordinator.buslab import (
    BusLearner,
    BusRobot,
    TerminalCaregiver,
    TerminalWorld,
    arm_owner,
    world_present,
)
from graspling.services.coordinator.experiment import plan
from graspling.services.coordinator.experiment.journal import DamagedFile, Journal, JournalError
from graspling.services.coordinator.experiment.manager import ExperimentManager
from graspling.services.coordinator.experiment.pool import Interrupted
from graspling.services.coordinator.experiment.progress import ConsoleProgress, LogHandler
from graspling.services.coordinator.supervision.knowledge import KnowledgeSource, ensure_knowledge
from graspling.services.coordinator.supervision.launcher import Child, graspling_command
from graspling.services.coordinator.supervision.stack import Stack, alive_in, robot_namespaces
from graspling.shared import keys
from graspling.shared.bus import Bus, BusConfig, open_session
from graspling.shared.caregiver_knowledge import Knowledge, load_knowledge
from graspling.shared.catalog import load_catalog
from graspling.shared.config import add_bus_arguments, bus_config_from, service_flags
from graspling.shared.errors import error_document
from graspling.shared.messages import EvaluateReply, TrainReply
from graspling.shared.sqlite_files import sqlite_damage
from graspling.shared.vocabulary import GRASP_STYLES, GraspStyle

log = logging.getLogger("graspling.coordinator")

SERVICE = "coordinator"
JOURNAL_NAME = "coordinator.sqlite"
LEARNER_STORE_NAME = "trials.db"  # the store of a learner started with --run-dir <run folder>
VIEW_PORT = 8765  # graspling view's default port


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="graspling experiment", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--config",
        default="thesis",
        choices=sorted(plan.PRESETS),
        help="thesis (the thesis' protocol: the operator's stage 1), autonomous (the robot's own stage 1), "
        "quick (CI), large (5x, for the learning curve)",
    )
    parser.add_argument("--style", default="both", choices=["side", "top", "both"], help="grasp style(s)")
    parser.add_argument("--out", help="the run folder (default runs/<config>-<date>-<time>)")
    parser.add_argument("--resume", metavar="DIR", help="continue the interrupted run in DIR")
    parser.add_argument("--sims", type=int, default=1, help="simulated robots running trials in parallel")
    parser.add_argument(
        "--catalog",
        help="object catalog YAML (icub-sim's format): the objects to use; passed to an icub-sim this command starts",
    )
    parser.add_argument("--seed", type=int, help="seed of every draw of the run (default: the config's, 0)")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override a config field (YAML value), e.g. --set test_random=20 (repeatable)",
    )
    parser.add_argument(
        "--use-running",
        action="store_true",
        help="start nothing; use the services alive on the bus, asking a person where "
        "world/* or caregiver/correct is absent",
    )
    parser.add_argument("--startup-timeout", type=float, default=240.0, help="s to wait for the services")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar (logs instead)")
    parser.add_argument("--json", action="store_true", help="print metrics.json at the end")
    parser.add_argument(
        "--view",
        nargs="?",
        type=int,
        const=VIEW_PORT,
        metavar="PORT",
        help=f"serve the live view of the run at http://127.0.0.1:PORT/ (default {VIEW_PORT}; graspling view)",
    )
    add_bus_arguments(parser)
    return parser


# ----------------------------------------------------------------------------------------- set-up


def _run_folder(args: argparse.Namespace) -> tuple[Path, str, plan.ExperimentConfig, tuple[GraspStyle, ...], bool]:
    """(folder, run id, config, styles, resumed) from the flags, or from the journal of --resume."""
    if args.resume:
        folder = Path(args.resume)
        journal_path = folder / JOURNAL_NAME
        if not journal_path.exists():
            raise SystemExit(f"--resume {folder}: no {JOURNAL_NAME} there; is it a run folder?")
        try:
            journal = Journal.open_existing(journal_path)
        except JournalError as error:
            raise SystemExit(f"--resume {folder}: {error}") from error  # the cause says bad_file
        try:
            config = plan.config_from_dict(journal.meta("config"))
            run_id = journal.meta("run_id")
            styles = tuple(journal.meta("styles"))
        finally:
            journal.close()
        store = folder / LEARNER_STORE_NAME
        if not args.use_running and store.exists() and (problem := sqlite_damage(store)) is not None:
            # the learner this command would start refuses it, and `up`-style restarts would hide why
            damaged = DamagedFile(f"{store}: {problem}; the file is left as it is")
            raise SystemExit(f"--resume {folder}: {damaged}") from damaged
        return folder, run_id, config, styles, True
    config = plan.preset(args.config)
    if args.seed is not None:
        config = config.with_overrides(seed=args.seed)
    if args.set:
        config = plan.apply_overrides(config, args.set)
    styles = tuple(GRASP_STYLES) if args.style == "both" else (args.style,)
    config = config.with_overrides(styles=styles)
    folder = Path(args.out) if args.out else Path("runs") / f"{config.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    if (folder / JOURNAL_NAME).exists():
        raise SystemExit(f"{folder} already holds a run; continue it with --resume {folder}, or pick another --out")
    return folder, folder.name, config, styles, False


def _setup_logging(folder: Path, progress: ConsoleProgress | None) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    root = logging.getLogger()
    root.setLevel(logging.INFO)
    for handler in list(root.handlers):
        root.removeHandler(handler)
    to_file = logging.FileHandler(folder / "coordinator.log")
    to_file.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    root.addHandler(to_file)
    terminal: logging.Handler = LogHandler(progress) if progress is not None else logging.StreamHandler(sys.stderr)
    terminal.setLevel(logging.WARNING)
    terminal.setFormatter(logging.Formatter("%(levelname)s %(message)s"))
    root.addHandler(terminal)


def _status_publisher(bus: Bus, progress: ConsoleProgress, stopping: threading.Event) -> threading.Thread:
    publisher = bus.publisher(keys.COORDINATOR_STATUS)

    def publish() -> None:
        while not stopping.wait(1.0):
            try:
                publisher.put(progress.status())
            except Exception:
                log.debug("status not published", exc_info=True)

    thread = threading.Thread(target=publish, name="status", daemon=True)
    thread.start()
    return thread


def _robots(
    base: Bus, namespaces: list[str], catalog: Path | None, use_running: bool, owner: str | None = None
) -> list[BusRobot]:
    robots = []
    for namespace in namespaces:
        bus = base.view(namespace)
        world = caregiver = None
        if use_running and not world_present(bus):
            if catalog is None:
                raise SystemExit(f"{namespace}: world/* is absent (a real lab?); give the objects with --catalog FILE")
            try:
                world = TerminalWorld([spec.to_message() for spec in load_catalog(catalog).values()])
            except (OSError, ValueError) as error:
                raise SystemExit(f"--catalog: {error}") from None
            log.warning("%s: no world/* — a person places the objects", namespace)
        robot = BusRobot(bus, world, owner=owner)
        if use_running and not any(e["service"] == "caregiver-sim" for e in alive_in(bus, namespace)):
            caregiver = TerminalCaregiver(robot.palm_now)
            robot.caregiver = caregiver
            log.warning("%s: no caregiver-sim — a person corrects the hand", namespace)
        robots.append(robot)
    return robots


def _steps(journal: Journal) -> dict[str, Any]:
    return {
        name: journal.step(name, TrainReply if "/train/" in name else EvaluateReply) for name in journal.step_names()
    }


def build_metrics(
    journal: Journal,
    config: plan.ExperimentConfig,
    run_id: str,
    styles: tuple[str, ...],
    extra: dict[str, Any],
    knowledge: Knowledge | None = None,
) -> dict[str, Any]:
    """metrics.json from the journal (every trial and step of the run) and the session's figures;
    ``knowledge``, the caregiver's measured success regions, scores the stage-1 labels (None: it is null)."""
    # in trial-key order, not journal order (which parallel robots change): the same trials, the same figures
    records = sorted((record for record, _extras, _state in journal.trials()), key=lambda r: r.trial_key)
    metrics: dict[str, Any] = {
        "run_id": run_id,
        **extra,
        "config": config.to_dict(),
        "trials_total": len(records),
        "styles": analysis.analyse(records, _steps(journal), config, run_id, styles, knowledge),
    }
    plain: dict[str, Any] = json.loads(json.dumps(metrics, default=_jsonable))
    return plain


def _jsonable(value: Any) -> Any:
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, tuple | set):
        return list(value)
    return str(value)


def _resumable(code: str, message: str, folder: Path, trials_safe: int) -> dict[str, Any]:
    """--json's answer when the run stopped short: why (the failure document), and how to go on."""
    return {
        **error_document(code, message),
        "folder": str(folder),
        "trials_safe": trials_safe,
        "resume": f"graspling experiment --resume {folder}",
    }


# ------------------------------------------------------------------------------------------- main


def started_service_flags(config: plan.ExperimentConfig, folder: Path, catalog: str | None) -> dict[str, list[str]]:
    """The flags of the services this command starts, per service: the learner's store in the run folder,
    icub-sim's catalog, and the featurizer's box - the one the config reaches from. A featurizer found
    running is not started here; every perception checks its box instead (trial.PerceptionMismatch)."""
    flags = {"learner": ["--run-dir", str(folder)], "featurizer": ["--bbox-kind", config.bbox_kind]}
    if catalog:
        flags["icub-sim"] = ["--catalog", str(catalog)]
    return flags


@dataclass
class RunContext:
    """One session of a run: what the flags (or the journal of --resume) chose, and what it holds open."""

    args: argparse.Namespace
    began: float  # time.monotonic() when the command started
    folder: Path
    run_id: str
    config: plan.ExperimentConfig
    styles: tuple[GraspStyle, ...]
    resumed: bool
    progress: ConsoleProgress
    journal: Journal
    bus_config: BusConfig
    namespaces: list[str]
    stack: Stack
    session: Any = None  # the zenoh session, once opened
    view: Child | None = None  # `graspling view` of the run (--view), once started
    ended: str = "interrupted"  # how this session ended, as its entry in the journal's sessions says


def main(argv: list[str] | None = None) -> int:
    """``graspling experiment``: run (or resume) an experiment and write its report.

    Exit code 0 when the run completed, 130 when interrupted (Ctrl-C, SIGTERM), 1 when it failed;
    the journal keeps every acked trial either way, for ``--resume``.
    """
    began = time.monotonic()
    args = build_parser().parse_args(argv)
    return run_experiment(open_run(args, began))


def open_run(args: argparse.Namespace, began: float) -> RunContext:
    """The run folder, its logging and journal, the bus and the stack of services, from the flags."""
    folder, run_id, config, styles, resumed = _run_folder(args)
    progress = ConsoleProgress(run_id, enabled=not args.no_progress)
    _setup_logging(folder, None if args.no_progress else progress)
    journal = Journal(folder / JOURNAL_NAME)
    if not resumed:
        journal.set_meta("run_id", run_id)
        journal.set_meta("config", config.to_dict())
        journal.set_meta("styles", list(styles))
        journal.set_meta("sessions", [])
    bus_config = bus_config_from(args)
    bus_config.mode, bus_config.listen = "client", []
    namespaces = robot_namespaces(bus_config.namespace, max(1, args.sims))
    stack = Stack(bus_config, namespaces, folder, started_service_flags(config, folder, args.catalog))
    return RunContext(
        args, began, folder, run_id, config, styles, resumed, progress, journal, bus_config, namespaces, stack
    )


def run_experiment(run: RunContext) -> int:
    """Run the session's trials and report them; on an interrupt or a failure say how to resume.

    Returns the exit code (0 completed, 130 interrupted, 1 failed). Whatever happens, the session is
    journaled, the services this command started are stopped and the journal is closed.
    """
    # Ctrl-C and SIGTERM raise KeyboardInterrupt, and also set an event the robots look at before each
    # trial: an interrupt that lands where Python cannot raise it (a finaliser, a callback) still stops
    # the run at the next trial instead of being lost.
    interrupt = threading.Event()

    def on_signal(_signum: int, _frame: object) -> None:
        interrupt.set()
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, on_signal)
    previous_int = signal.signal(signal.SIGINT, on_signal)
    stopping = threading.Event()
    code = 0
    try:
        _report(run, _run_trials(run, interrupt, stopping))
    except (KeyboardInterrupt, Interrupted):
        _say_interrupted(run)
        code = 130
    except Exception as error:  # the journal stays whole: say so, and how to go on
        _say_failed(run, error)
        code = 1
        run.ended = "failed"
    finally:
        stopping.set()
        if run.ended != "completed":  # an interrupted or failed session's time counts in the run's wall time too
            run.journal.set_meta(
                "sessions",
                [
                    *run.journal.meta("sessions", []),
                    {"wall_s": time.monotonic() - run.began, "resumed": run.resumed, "ended": run.ended},
                ],
            )
        signal.signal(signal.SIGTERM, previous)
        signal.signal(signal.SIGINT, previous_int)
        _close(run)
    return code


def _run_trials(run: RunContext, interrupt: threading.Event, stopping: threading.Event) -> dict[str, Any]:
    """Join the bus, start what is missing, run the trials; metrics.json's content."""
    args, progress = run.args, run.progress
    progress.note(
        f"run {run.run_id} ({run.config.name}, {', '.join(run.styles)}) in {run.folder}"
        + (" — resuming" if run.resumed else "")
    )
    knowledge = _caregiver_knowledge(run)
    if not args.use_running:
        run.stack.start_router_if_needed()
    if args.view is not None:
        run.view = _start_view(run, args.view)
    run.session = open_session(run.bus_config)
    base = Bus(run.session, run.bus_config.namespace, owns_session=False)
    if args.use_running:
        started: dict[str, list[str]] = {}
        for namespace, absent in run.stack.missing(base).items():
            log.warning("%s: not alive: %s (--use-running starts nothing)", namespace, ", ".join(absent))
    else:
        started = run.stack.ensure(base, timeout_s=args.startup_timeout)
    if started:
        progress.note("started " + "; ".join(f"{ns}: {', '.join(s)}" for ns, s in started.items()))
    startup_s = time.monotonic() - run.began
    catalog = Path(args.catalog) if args.catalog else None
    robots = _robots(base, run.namespaces, catalog, args.use_running, arm_owner(run.run_id))
    _status_publisher(base, progress, stopping)
    manager = ExperimentManager(
        run.config, run.run_id, robots, BusLearner(base), run.journal, progress, stopping=interrupt
    )
    try:
        outcome = manager.run(run.styles)
    finally:
        for robot in robots:  # the arms' leases: given up, so nothing puts an arm away after the run
            robot.close()
    progress.close()
    sessions: list[dict[str, Any]] = [
        *run.journal.meta("sessions", []),
        {
            "wall_s": time.monotonic() - run.began,
            "startup_s": startup_s,
            "experiment_s": outcome.wall_s,
            "resumed": run.resumed,
            "ended": "completed",
        },
    ]
    run.journal.set_meta("sessions", sessions)
    run.ended = "completed"
    extra = {
        "wall_s": sum(s["wall_s"] for s in sessions),
        "startup_s": startup_s,
        "experiment_s": outcome.wall_s,
        "sessions": sessions,
        "robots": outcome.robots,
        "retried_trials": manager.retries,
        "perception_failures": manager.perception_failures,
        "service_restarts": run.stack.restarts(),
        "started_services": run.stack.started,
        "mode_seconds": dict(progress.mode_seconds),
        "caregiver_knowledge": None if knowledge is None else knowledge.describe(),
    }
    # the labels are scored against the regions the caregiver went by (the simulator's truth); under
    # --use-running (a real lab, perhaps) there is none to score against
    scored_by = None if knowledge is None else load_knowledge(knowledge.path)
    return build_metrics(run.journal, run.config, run.run_id, run.styles, extra, knowledge=scored_by)


def _caregiver_knowledge(run: RunContext) -> KnowledgeSource | None:
    """The knowledge the caregiver-sim this run starts goes by (scanned now when its catalog has none: the
    run says so), handed to it with ``--knowledge``; None under ``--use-running``, where the running
    caregiver's own knowledge is what it is (its log names it)."""
    if run.args.use_running:
        return None
    catalog = Path(run.args.catalog) if run.args.catalog else None
    try:
        source = ensure_knowledge(catalog, run.args.sims, run.folder / "logs", step_m=run.config.knowledge_scan_step_m)
    except (OSError, ValueError) as error:
        raise SystemExit(f"--catalog: {error}") from None
    if source.how == "scanned":
        run.progress.note(f"the caregiver's knowledge of this catalog: scanned now in {source.scan_s:.0f} s")
    elif source.how == "cached":
        run.progress.note(f"the caregiver's knowledge of this catalog: an earlier scan ({source.path})")
    run.stack.extra_args.setdefault("caregiver-sim", []).extend(["--knowledge", str(source.path)])
    return source


def _report(run: RunContext, metrics: dict[str, Any]) -> None:
    """Write metrics.json and report.md, and say the verdicts (--json: stdout is metrics.json alone)."""
    (run.folder / "metrics.json").write_text(json.dumps(metrics, indent=1))
    report = write_report(run.folder, metrics)
    said = sys.stderr if run.args.json else sys.stdout
    for line in analysis.verdicts(metrics["styles"], metrics):
        print(line, file=said)
    print(f"wall time {metrics['wall_s']:.0f} s; report: {report}", file=said)
    if run.args.json:
        print(json.dumps(metrics, indent=1))


def _say_interrupted(run: RunContext) -> None:
    run.progress.close()
    safe = run.journal.count("acked")
    print(
        f"\ninterrupted: {safe} trials are safe in {run.folder}; continue with\n"
        f"  graspling experiment --resume {run.folder}",
        file=sys.stderr,
    )
    if run.args.json:
        print(json.dumps(_resumable("interrupted", "interrupted", run.folder, safe)))


def _say_failed(run: RunContext, error: Exception) -> None:
    run.progress.close()
    log.exception("the experiment failed")
    print(
        f"experiment failed: {type(error).__name__}: {error} (traceback in {run.folder / 'coordinator.log'});\n"
        f"{run.journal.count('acked')} trials are safe; continue with  graspling experiment --resume {run.folder}",
        file=sys.stderr,
    )
    if run.args.json:
        message = f"{type(error).__name__}: {error}"
        print(json.dumps(_resumable("failed", message, run.folder, run.journal.count("acked"))))


def _start_view(run: RunContext, port: int) -> Child:
    """``graspling view`` on ``port`` for the run's bus, as a child whose log is logs/view.log."""
    argv = [*graspling_command(), "view", "--port", str(port), *service_flags(run.bus_config)]
    (run.folder / "logs").mkdir(parents=True, exist_ok=True)
    view = Child("view", argv, run.folder / "logs" / "view.log")
    view.start(dict(os.environ, PYTHONUNBUFFERED="1"))
    run.progress.note(f"live view: http://127.0.0.1:{port}/ (logs/view.log)")
    return view


def _stop_view(view: Child) -> None:
    process = view.process
    if process is not None and process.poll() is None:
        process.terminate()
        try:
            process.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(timeout=5.0)
    if view.log_file is not None:
        view.log_file.close()


def _close(run: RunContext) -> None:
    """Close the session, stop the services this command started, close the journal."""
    if run.view is not None:
        _stop_view(run.view)
    if run.session is not None:
        try:
            run.session.close()
        except Exception:
            log.debug("closing the session failed", exc_info=True)
    run.stack.stop()
    run.journal.close()


if __name__ == "__main__":
    raise SystemExit(main())
