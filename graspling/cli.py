"""The `graspling` command.

    graspling up                         # router + every service on this machine (Ctrl-C stops all)
    graspling up --secure                # ... each with its own credentials, behind an access policy
    graspling run icub-sim               # one service alone (compose, hardware swaps)
    graspling router                     # zenoh's router mode on tcp/127.0.0.1:7447
    graspling bus ls --json              # who is alive
    graspling bus hz icub/skin/right_hand --seconds 5
    graspling bus call world/objects '{}'
    graspling bus contract --markdown
    graspling bus check --service icub-sim
    graspling bench bus --json
    graspling bench soak --seconds 120 --json   # the stack left running: rates, lost, RSS growth, restarts
    graspling bench view --json                 # the live view's cost: the stack's CPU, page open or not
    graspling record kinect/points icub/right_arm/state --out r.mcap --seconds 10
    graspling replay r.mcap --loop       # stands in for kinect-sim: featurizer and bus check work on it
    graspling experiment --config quick  # the whole experiment, ending in a report
    graspling experiment --config quick --record   # ... with its bus traffic in <run folder>/bus.mcap
    graspling compare runs/seed0 runs/seed1   # two-stage against the control over several runs
    graspling fidelity --sims 2 --json   # the simulated lab measured: workspace, success regions, errors
    graspling view                       # the robots live in the browser: http://127.0.0.1:8765/

Every verb takes the bus flags (--mode, --connect, --listen, --ns, --zenoh-config) and --json.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import zenoh

from graspling.json_stdout import CommandFailed, JsonOutput, json_alone_on_stdout
from graspling.shared.bus import DEFAULT_ROUTER, BusConfig, temporary_bus
from graspling.shared.config import add_bus_arguments, bus_config_from
from graspling.shared.services import SERVICES, always_on, service
from graspling.shared.session import no_session_message, tried_endpoints

BENCHES = {
    "bus": "graspling.bench.bus",
    "sim": "graspling.bench.sim",
    "perception": "graspling.bench.perception",
    "learner": "graspling.bench.learner",
    "record": "graspling.bench.record",
    "soak": "graspling.bench.soak",
    "view": "graspling.bench.view",
}


def _print(args: argparse.Namespace, data: Any, text: str | None = None) -> None:
    if getattr(args, "json", False) or text is None:
        print(json.dumps(data, indent=2))
    else:
        print(text)


# ------------------------------------------------------------------------------------------- verbs


def cmd_run(args: argparse.Namespace, rest: list[str]) -> int:
    entry = service(args.service)
    module = importlib.import_module(entry.module)
    return int(module.main(rest) or 0)


def cmd_router(args: argparse.Namespace) -> int:
    from graspling.router import run_router
    from graspling.security.exposure import refusal
    from graspling.security.secrets import SecretsFolder

    listen = args.listen or [DEFAULT_ROUTER]  # the router listens where told, not on GRASPLING_LISTEN
    zenoh_config = bus_config_from(args).zenoh_config
    if args.secure:  # the router config `graspling up --secure` wrote (credentials and policy)
        zenoh_config = str(SecretsFolder(Path(args.secrets)).router_config)
        if not Path(zenoh_config).is_file():
            raise SystemExit(f"graspling router: no {zenoh_config}; `graspling up --secure --only-secrets` makes it")
    reason = refusal(listen, zenoh_config, args.insecure)
    if reason:
        print(f"graspling router: {reason}", file=sys.stderr)
        return 2
    return run_router(listen, zenoh_config)


def _up_secrets(args: argparse.Namespace, bus: BusConfig, router_listen: list[str] | None) -> dict[str, str]:
    """`up --secure`: create or reuse the credentials, write every config; each child's config file."""
    from graspling.security import policy, secrets

    if bus.zenoh_config:
        raise SystemExit(
            "graspling up: --secure writes every process's zenoh config; drop --zenoh-config (GRASPLING_ZENOH_CONFIG)"
        )
    connect, listen, dictionary_at = bus.connect, router_listen or bus.connect, None
    if args.compose:  # the configs compose.yaml mounts into its containers
        connect, listen, dictionary_at = secrets.COMPOSE_CONNECT, secrets.COMPOSE_LISTEN, secrets.COMPOSE_DICTIONARY
    folder, made = secrets.ensure(
        Path(args.secrets), connect, listen, bus.namespace.split("/")[0], args.rotate_secrets, dictionary_at
    )
    controller = folder.client_config(policy.CONTROLLER)
    if args.json:
        print(json.dumps({"event": "secure", "secrets": str(folder.path), "new": made, "controller": str(controller)}))
    else:
        said = "new passwords for " + ", ".join(made) if made else "passwords kept"
        print(f"[up] secure    {folder.path}: {said}; tools join with --zenoh-config {controller}", flush=True)
    if args.compose and os.geteuid() == 0:  # the containers' user reads them (mounted with mode 0600)
        for path in secrets.container_files(folder):
            os.chown(path, secrets.IMAGE_UID, secrets.IMAGE_UID)
    elif args.compose:
        files = " ".join(str(path) for path in secrets.container_files(folder))
        print(f"[up] the containers read these as uid {secrets.IMAGE_UID}: sudo chown {secrets.IMAGE_UID} {files}")
    configs = {name: str(folder.client_config(name)) for name in policy.SERVICE_IDENTITIES}
    return {**configs, "router": str(folder.router_config)}


def cmd_up(args: argparse.Namespace) -> int:
    from graspling.security.exposure import refusal
    from graspling.services.coordinator.supervision.launcher import Launcher

    names = [entry.name for entry in always_on()]
    if args.only:
        wanted = [n.strip() for n in args.only.split(",") if n.strip()]
        for name in wanted:
            service(name)  # unknown names fail here, naming the known ones
        names = wanted
    if (args.only_secrets or args.compose or args.rotate_secrets) and not args.secure:
        raise SystemExit("graspling up: --only-secrets, --compose and --rotate-secrets go with --secure")
    if args.compose and not args.only_secrets:  # its configs name tcp/router:7447, compose's network
        raise SystemExit("graspling up: --compose writes compose's configs; it goes with --only-secrets")
    bus = bus_config_from(args)
    bus.mode = "client"
    bus.listen = []
    router_listen = None if args.no_router else (args.listen or bus.connect)
    child_configs = _up_secrets(args, bus, router_listen) if args.secure else None
    if args.only_secrets:
        return 0
    reason = refusal(router_listen or [], child_configs["router"] if child_configs else None, args.insecure)
    if reason:
        print(f"graspling up: {reason}", file=sys.stderr)
        return 2
    launcher = Launcher(names, bus, router_listen, Path(args.log_dir), emit_json=args.json, child_configs=child_configs)
    return launcher.run()


# s a bus verb waits for the router: a person at a terminal hears "no router" after this, not after a
# service's patient 10 s (services wait for a router that `up` or compose may still be starting)
BUS_TOOL_OPEN_TIMEOUT_S = 3.0


def _tool_bus_config(args: argparse.Namespace) -> BusConfig:
    return dataclasses.replace(bus_config_from(args), open_timeout_s=BUS_TOOL_OPEN_TIMEOUT_S)


def cmd_bus(args: argparse.Namespace) -> int:
    from graspling import bustools, contract

    if args.bus_verb == "contract":
        if args.markdown:
            print(contract.contract_markdown())
        elif args.json:
            print(contract.dumps(contract.contract_json()))
        else:
            print(contract.contract_text())
        return 0
    if args.bus_verb == "check":
        from graspling.checks import run_checks

        with temporary_bus(_tool_bus_config(args)) as bus:
            report = run_checks(
                bus, services=args.service or None, seconds=args.seconds, rate_tolerance=args.rate_tolerance
            )
        _print(args, report.as_json(), report.as_text())
        return 0 if report.passed else 1
    with temporary_bus(_tool_bus_config(args)) as bus:
        if args.bus_verb == "ls":
            time.sleep(args.settle)
            alive = bustools.list_alive(bus, args.timeout)
            text = "\n".join(f"{a['service']:<14} {a['version']:<8} contract {a['contract']}" for a in alive)
            _print(args, {"namespace": bus.namespace, "services": alive}, text or "(no services alive)")
            return 0
        if args.bus_verb == "echo":
            samples = bustools.echo(bus, args.key, args.count, args.timeout, args.full)
            if not samples:
                message = f"no sample of {args.key} within {args.timeout:g} s"
                raise CommandFailed("no_samples", message, bustools.NOTHING, key=args.key)
            for sample in samples:  # --json: one document a line, as they come (JSON Lines)
                print(json.dumps(sample, indent=None if args.json else 2))
            return 0
        if args.bus_verb == "hz":
            rate = bustools.measure_rate(bus, args.key, args.seconds)
            if not rate.samples:
                message = f"no sample of {args.key} in {rate.seconds:g} s" + (
                    f" (declared {rate.declared_hz:g} Hz)" if rate.declared_hz else ""
                )
                raise CommandFailed("no_samples", message, bustools.NOTHING, key=args.key, rate=rate.__dict__)
            text = (
                f"{rate.key}: {rate.rate_hz or 0:.1f} Hz from publisher stamps "
                f"({rate.arrival_rate_hz:.1f} Hz arrivals), {rate.samples} samples in "
                f"{rate.seconds:.1f} s, {rate.dropped} dropped, {rate.malformed} malformed"
                + (f"; declared >= {rate.declared_hz:g} Hz" if rate.declared_hz else "")
            )
            _print(args, rate.__dict__, text)
            return 0
        if args.bus_verb == "call":
            print(json.dumps(bustools.call_json(bus, args.key, args.body, args.timeout), indent=2))
            return 0
    raise AssertionError(args.bus_verb)


def cmd_bench(args: argparse.Namespace, rest: list[str]) -> int:
    module = importlib.import_module(BENCHES[args.bench])
    return int(module.main(rest + (["--json"] if args.json else [])) or 0)


def cmd_experiment(args: argparse.Namespace, rest: list[str]) -> int:
    # --record starts the recorder beside the run; without it this is the coordinator's own command
    from graspling.recording import experiment_record

    return int(experiment_record.main(rest) or 0)


def cmd_record(args: argparse.Namespace, rest: list[str]) -> int:
    from graspling.recording import record

    return int(record.main(rest) or 0)


def cmd_replay(args: argparse.Namespace, rest: list[str]) -> int:
    from graspling.recording import replay

    return int(replay.main(rest) or 0)


def cmd_compare(args: argparse.Namespace, rest: list[str]) -> int:
    module = importlib.import_module("graspling.services.coordinator.analysis.compare")
    return int(module.main(rest) or 0)


def cmd_fidelity(args: argparse.Namespace, rest: list[str]) -> int:
    module = importlib.import_module("graspling.fidelity.command")
    return int(module.main(rest) or 0)


def cmd_knowledge(args: argparse.Namespace, rest: list[str]) -> int:
    module = importlib.import_module("graspling.tools.caregiver_knowledge")
    return int(module.main(rest) or 0)


def cmd_view(args: argparse.Namespace, rest: list[str]) -> int:
    module = importlib.import_module("graspling.view.command")
    return int(module.main(rest) or 0)


def cmd_perceive(args: argparse.Namespace, rest: list[str]) -> int:
    module = importlib.import_module("graspling.perceive")
    return int(module.main(rest) or 0)


# ------------------------------------------------------------------------------------------ parser


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="graspling", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    verbs = parser.add_subparsers(dest="verb", required=True)

    run = verbs.add_parser("run", help="run one service (its own flags follow; see run SERVICE --help)", add_help=False)
    run.add_argument("service", choices=[e.name for e in SERVICES])

    router = verbs.add_parser("router", help="run zenoh's router mode (the embedded router)")
    add_bus_arguments(router)
    _add_exposure_arguments(router, "use <secrets>/router.json5 (made by `graspling up --secure`)")

    up = verbs.add_parser("up", help="router + every service as child processes; Ctrl-C stops all")
    add_bus_arguments(up)
    up.add_argument("--only", help="comma-separated services to start (default: all always-on ones)")
    up.add_argument("--no-router", action="store_true", help="use a router that is already running")
    up.add_argument("--log-dir", default="logs", help="one log file per service here (default logs/)")
    up.add_argument("--json", action="store_true", help="events as JSON lines")
    _add_exposure_arguments(up, "credentials, access control and one zenoh config per identity (docs/security.md)")
    up.add_argument("--rotate-secrets", action="store_true", help="with --secure: new passwords for every identity")
    up.add_argument("--only-secrets", action="store_true", help="with --secure: write the secrets folder and exit")
    up.add_argument(
        "--compose", action="store_true", help="with --only-secrets: the configs compose.yaml mounts (tcp/router:7447)"
    )

    bus = verbs.add_parser("bus", help="inspect and probe a running bus")
    bus_verbs = bus.add_subparsers(dest="bus_verb", required=True)
    ls = bus_verbs.add_parser("ls", help="services alive (liveliness tokens), with versions")
    ls.add_argument("--timeout", type=float, default=1.0, help="s to collect tokens")
    ls.add_argument("--settle", type=float, default=0.3, help="s to let the session learn tokens first")
    echo = bus_verbs.add_parser("echo", help="print decoded samples of a key (arrays summarised)")
    echo.add_argument("key")
    echo.add_argument("--count", type=int, default=1)
    echo.add_argument("--timeout", type=float, default=5.0)
    echo.add_argument("--full", action="store_true", help="print arrays whole")
    hz = bus_verbs.add_parser("hz", help="rate of a key from its publisher's stamps, plus drops")
    hz.add_argument("key")
    hz.add_argument("--seconds", type=float, default=5.0)
    call = bus_verbs.add_parser("call", help="call an rpc with a JSON body; exit 0 result, 1 no answer, 2 error")
    call.add_argument("key")
    call.add_argument("body", nargs="?", default="{}")
    call.add_argument("--timeout", type=float, default=None, help="s (default: the key's own timeout)")
    contract = bus_verbs.add_parser("contract", help="the key table")
    contract.add_argument("--markdown", action="store_true")
    check = bus_verbs.add_parser("check", help="hold live services against the contract")
    check.add_argument("--service", action="append", help="only this service's keys (repeatable)")
    check.add_argument("--seconds", type=float, default=3.0, help="s to watch each publication")
    check.add_argument(
        "--rate-tolerance",
        type=float,
        default=0.98,
        help="fraction of its declared rate a publication must reach (the window's edges cost ~2 %%)",
    )
    for sub in (ls, echo, hz, call, contract, check):
        add_bus_arguments(sub)
        sub.add_argument(
            "--json",
            action="store_true",
            help='JSON alone on stdout, a failure as {"error": {"code": ..., "message": ...}}'
            + (" (one document a line, a sample each)" if sub is echo else ""),
        )

    bench = verbs.add_parser("bench", help="benchmarks; each prints {'figures': ...} with --json", add_help=False)
    bench.add_argument("bench", choices=sorted(BENCHES))
    bench.add_argument("--json", action="store_true")

    verbs.add_parser("experiment", help="the whole experiment, ending in a report (see --help)", add_help=False)
    verbs.add_parser("record", help="record the bus into an MCAP file (see --help)", add_help=False)
    verbs.add_parser("replay", help="publish a recording again, standing in for kinect-sim", add_help=False)
    verbs.add_parser("perceive", help="Figure 5.1/5.2 pictures of the placed object", add_help=False)
    verbs.add_parser("compare", help="two-stage against the control over several run folders", add_help=False)
    verbs.add_parser("fidelity", help="the simulated lab measured: workspace, success regions, errors", add_help=False)
    verbs.add_parser("view", help="a live, read-only view of the robots in the browser (see --help)", add_help=False)
    verbs.add_parser(
        "knowledge", help="the caregiver's measured success regions: make them (scan) or check them", add_help=False
    )
    return parser


def _add_exposure_arguments(parser: argparse.ArgumentParser, secure_help: str) -> None:
    """--secure, --secrets and --insecure of `up` and `router`."""
    parser.add_argument("--secure", action="store_true", help=secure_help)
    parser.add_argument(
        "--secrets", default=".graspling/secrets", help="the secrets folder (default .graspling/secrets/, mode 0700)"
    )
    parser.add_argument(
        "--insecure", action="store_true", help="allow an open router on a non-loopback address (a network of yours)"
    )


PASSTHROUGH = {
    "run": cmd_run,
    "bench": cmd_bench,
    "experiment": cmd_experiment,
    "record": cmd_record,
    "replay": cmd_replay,
    "perceive": cmd_perceive,
    "compare": cmd_compare,
    "fidelity": cmd_fidelity,
    "view": cmd_view,
    "knowledge": cmd_knowledge,
}


# The verbs a person or a script runs to get an answer (run, router and up are long-lived processes whose
# stdout is a log or a stream of events): their --json output is JSON alone, failures included, and none
# ends in a traceback.
TOOL_VERBS = frozenset({"bus", "bench", "experiment", "compare", "perceive", "record", "replay", "knowledge"})


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    verb = argv[0] if argv else None
    if verb not in TOOL_VERBS:
        try:
            return _main(argv)
        except CommandFailed as failed:  # `up` or `router` with no bus to open: one line, no traceback
            print(f"graspling {verb}: {failed.message}", file=sys.stderr)
            return failed.exit_code
    if "--json" not in argv:
        return _tool(verb, argv, None)
    with json_alone_on_stdout() as output:
        return _tool(verb, argv, output)


def _tool(verb: str, argv: list[str], output: JsonOutput | None) -> int:
    """A tool verb, its failure as one line on stderr; with ``output`` (--json) as ``{"error": {…}}`` too.

    The error object's ``code``: a :class:`CommandFailed`'s own, ``usage`` for argparse's errors,
    ``interrupted``, ``failed`` for a command's ``SystemExit("why")`` (or the ``error_code`` of the error it
    was raised from: ``bad_file`` for a damaged journal) or a non-zero exit it did not explain, ``internal``
    for an unexpected exception. The message is the line printed on stderr.
    """
    failure: CommandFailed | None = None
    code = 0
    try:
        code = _main(argv)
    except CommandFailed as failed:
        line = f"graspling {verb}: {failed.message}"
        print(line, file=sys.stderr)
        failure = CommandFailed(failed.code, line, failed.exit_code, **failed.details)
    except SystemExit as exit:  # argparse's usage errors (already on stderr), a command's SystemExit("why")
        if not exit.code:
            return 0  # --help
        if isinstance(exit.code, int):
            kind = "usage" if exit.code == 2 else "failed"
            said = output.last_error_line if output is not None else ""
            failure = CommandFailed(kind, said or f"graspling {verb} failed (exit code {exit.code})", exit.code)
        else:
            print(exit.code, file=sys.stderr)
            # a SystemExit raised from an error that has a code (a damaged journal: bad_file) keeps it
            failure = CommandFailed(str(getattr(exit.__cause__, "error_code", "failed")), str(exit.code), 1)
    except KeyboardInterrupt:
        print(f"graspling {verb}: interrupted", file=sys.stderr)
        failure = CommandFailed("interrupted", f"graspling {verb}: interrupted", 130)
    except Exception as error:
        if os.environ.get("GRASPLING_TRACEBACK"):
            raise
        line = f"graspling {verb}: {type(error).__name__}: {error} (GRASPLING_TRACEBACK=1 shows where)"
        print(line, file=sys.stderr)
        failure = CommandFailed("internal", line, 1)
    if failure is None and code != 0 and output is not None and not output.printed:
        # a failure that printed nothing: its reason, the line a person reads on stderr, as the JSON
        said = output.last_error_line or f"graspling {verb} failed (exit code {code})"
        failure = CommandFailed("failed", said, code)
    if failure is None:
        return code
    if output is not None and not output.printed:
        print(json.dumps(failure.as_json()))
    return failure.exit_code


def _main(argv: list[str]) -> int:
    parser = build_parser()
    args, rest = parser.parse_known_args(argv)
    if args.verb in PASSTHROUGH:
        return PASSTHROUGH[args.verb](args, rest)
    if rest:
        parser.error(f"unrecognized arguments: {' '.join(rest)}")
    handlers = {"router": cmd_router, "up": cmd_up, "bus": cmd_bus}
    try:
        return handlers[args.verb](args)
    except zenoh.ZError as error:  # no router at --connect, a malformed endpoint: say so in one line
        config = bus_config_from(args) if hasattr(args, "connect") else BusConfig()
        message = no_session_message(config, error)
        raise CommandFailed("no_router", message, 2, connect=tried_endpoints(config)) from None


if __name__ == "__main__":
    sys.exit(main())
