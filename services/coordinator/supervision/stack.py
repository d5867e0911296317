"""The services an experiment needs: use the ones that run, start (and later stop) the missing ones.

An experiment needs every always-on service of the process table (``graspling.shared.services``): the
per-robot ones (icub-sim, kinect-sim, featurizer, caregiver-sim) in every robot namespace, and the others
(the learner) once under the base namespace. ``Stack.ensure`` looks at the liveliness tokens: what is alive
is used as it is (a `graspling up`, a compose deployment, a hardware bridge); what is missing is started as
supervised child processes with the :class:`~graspling.services.coordinator.supervision.launcher.Launcher`
— which restarts a child that dies, as `graspling up` does — and the router too when nothing listens on the
endpoint. Children's logs go to ``<run folder>/logs/``; ``Stack.stop`` stops only what this stack started.
"""

from __future__ import annotations

import logging
import socket
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from graspling.services.coordinator.supervision.launcher import Child, Launcher
from graspling.shared.bus import Bus, BusConfig, resolved
from graspling.shared.services import experiment_services

log = logging.getLogger("graspling.coordinator")

ROBOT_SERVICES = experiment_services(per_robot=True)  # in every robot namespace
BASE_SERVICES = experiment_services(per_robot=False)  # once, under the base namespace
# s a service may show two liveliness tokens before the experiment refuses to go on: a service SIGKILLed
# and restarted shows its old token until the router sees the old session close (at once on one host)
DUPLICATE_GRACE_S = 3.0


class DuplicateService(SystemExit):
    """Two liveliness tokens of one service in one namespace: two processes would answer its keys, and
    only the owner may speak for a key. ``tokens`` are their keys. A SystemExit: the command stops with
    this one line (no traceback), and nothing on the way takes it for a fault to wait through."""

    def __init__(self, namespace: str, service: str, tokens: list[str]) -> None:
        super().__init__(
            f"the experiment stops: {len(tokens)} {service} services are alive in {namespace}: "
            f"{' and '.join(tokens)}; stop all but one (only one process may speak for a service's keys)"
        )
        self.namespace = namespace
        self.service = service
        self.tokens = tokens


def robot_namespaces(base: str, sims: int) -> list[str]:
    """One robot: the base namespace itself; N robots: ``<base>/sim1`` … ``<base>/simN``."""
    return [base] if sims <= 1 else [f"{base}/sim{i}" for i in range(1, sims + 1)]


def endpoint_listening(endpoint: str, timeout_s: float = 0.5) -> bool:
    """Whether something accepts TCP connections at a zenoh endpoint like ``tcp/127.0.0.1:7447``."""
    kind, _, address = endpoint.partition("/")
    if kind != "tcp":
        return True  # other transports: let zenoh find out
    parsed = urlsplit(f"//{address}")
    if parsed.hostname is None or parsed.port is None:
        return True
    try:
        with socket.create_connection((parsed.hostname, parsed.port), timeout=timeout_s):
            return True
    except OSError:
        return False


SECRETS_MARKER = "dictionary.txt"  # a secrets folder of `graspling up --secure` holds it (graspling.security)


def identity_configs(zenoh_config: str | None, children: list[str]) -> dict[str, str]:
    """Each child's own identity config, when the experiment's config sits in a secrets folder of
    `graspling up --secure`: ``<folder>/<child>.json5`` ("router" included). Otherwise none: the
    children take the experiment's file, as before."""
    if not zenoh_config:
        return {}
    folder = Path(zenoh_config).parent
    if not (folder / SECRETS_MARKER).is_file():
        return {}
    return {name: str(folder / f"{name}.json5") for name in children if (folder / f"{name}.json5").is_file()}


class QuietLauncher(Launcher):
    """A Launcher that logs its events (started, exited, restarted) instead of printing them: the
    terminal belongs to the progress bar. ``events`` keeps them: (wall time, kind, service, pid)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:  # Launcher's own parameters
        super().__init__(*args, **kwargs)
        self.events: list[tuple[float, str, str, int | None]] = []

    def event(self, kind: str, child: Child, **extra: object) -> None:
        pid = child.process.pid if child.process else None
        details = " ".join(f"{k}={v}" for k, v in extra.items())
        level = logging.WARNING if kind in ("exited", "restarted") else logging.INFO
        log.log(level, "[stack] %s %s pid %s %s", kind, child.name, pid, details)
        self.events.append((time.time(), kind, child.name, pid))


@dataclass
class Stack:
    """The services of one experiment, found alive or started here."""

    bus_config: BusConfig  # how the coordinator reaches the router (client mode)
    namespaces: list[str]  # the robots' namespaces
    run_dir: Path  # the learner's store and the children's logs go here when this stack starts them
    extra_args: dict[str, list[str]] = field(default_factory=dict)  # per service, for started children
    coming_up_grace_s: float = 30.0  # s to wait for the rest of a partly alive stack before starting it here
    launchers: list[QuietLauncher] = field(default_factory=list)
    _threads: list[threading.Thread] = field(default_factory=list)

    @property
    def started(self) -> list[str]:
        return [f"{launcher.bus.namespace}:{child.name}" for launcher in self.launchers for child in launcher.children]

    def start_router_if_needed(self) -> bool:
        """Start a router on the endpoint when nothing listens there; True if one was started."""
        endpoint = resolved(self.bus_config).connect[0]  # a secure identity's file names its router
        if endpoint_listening(endpoint):
            return False
        log.info("no router at %s: starting one", endpoint)
        self._launch([], self.bus_config.namespace, router_listen=[endpoint])
        deadline = time.monotonic() + 15.0
        while not endpoint_listening(endpoint):
            if time.monotonic() > deadline:
                raise RuntimeError(f"the router started on {endpoint} does not listen (see {self.run_dir}/logs)")
            time.sleep(0.1)
        return True

    def wanted(self) -> dict[str, list[str]]:
        """Per namespace, the services the experiment needs."""
        wanted = {ns: list(ROBOT_SERVICES) for ns in self.namespaces}
        wanted.setdefault(self.bus_config.namespace, []).extend(BASE_SERVICES)
        return wanted

    def missing(self, bus: Bus) -> dict[str, list[str]]:
        """Per namespace, the services with no liveliness token."""
        return self._missing_in(self._views(bus))

    def _views(self, bus: Bus) -> dict[str, Bus]:
        """One view of ``bus`` per wanted namespace, made once for a polling loop to reuse."""
        return {namespace: bus.view(namespace) for namespace in self.wanted()}

    def _missing_in(self, views: dict[str, Bus]) -> dict[str, list[str]]:
        """Per namespace, the services with no token; :class:`DuplicateService` when one shows two tokens
        for longer than ``DUPLICATE_GRACE_S``."""
        out = {}
        for namespace, services in self.wanted().items():
            tokens = alive_in(views[namespace], namespace)
            if duplicated_tokens(tokens):
                tokens = _refuse_duplicates(views[namespace], namespace)
            alive = {entry["service"] for entry in tokens}
            absent = [s for s in services if s not in alive]
            if absent:
                out[namespace] = absent
        return out

    def ensure(self, bus: Bus, start: bool = True, timeout_s: float = 240.0) -> dict[str, list[str]]:
        """Start what is missing (unless ``start`` is False) and wait until every service is alive.

        Returns what was started, per namespace. Raises RuntimeError naming what never came up.
        """
        views = self._views(bus)
        missing = self._missing_in(views)
        if missing and start and missing != self.wanted():  # part of the stack is alive
            missing = self._wait_for_the_rest(views, missing)
        if missing and start:
            for namespace, services in missing.items():
                log.info("starting %s under %s", ", ".join(services), namespace)
                self._launch(services, namespace)
        deadline = time.monotonic() + timeout_s
        still = missing
        while still:
            if time.monotonic() > deadline:
                absent = "; ".join(f"{ns}: {', '.join(s)}" for ns, s in still.items())
                raise RuntimeError(f"not alive after {timeout_s:.0f} s: {absent} (logs in {self.run_dir / 'logs'})")
            if not start:
                raise RuntimeError("not running: " + "; ".join(f"{ns}: {', '.join(s)}" for ns, s in still.items()))
            time.sleep(0.5)
            still = self._missing_in(views)
        return missing

    def _wait_for_the_rest(self, views: dict[str, Bus], missing: dict[str, list[str]]) -> dict[str, list[str]]:
        """Part of the stack is alive: it may be coming up (a `graspling up` or compose just started), and a
        second learner or kinect beside it would answer the same keys. Give the rest ``coming_up_grace_s``."""
        log.info(
            "part of the stack is alive; waiting up to %.0f s for %s before starting them",
            self.coming_up_grace_s,
            "; ".join(f"{ns}: {', '.join(s)}" for ns, s in missing.items()),
        )
        deadline = time.monotonic() + self.coming_up_grace_s
        while missing and time.monotonic() < deadline:
            time.sleep(0.5)
            missing = self._missing_in(views)
        return missing

    def _launch(self, services: list[str], namespace: str, router_listen: list[str] | None = None) -> None:
        config = BusConfig(
            mode="client",
            connect=list(self.bus_config.connect),
            listen=[],
            namespace=namespace,
            zenoh_config=self.bus_config.zenoh_config,
        )
        extra = {name: list(self.extra_args.get(name, [])) for name in services}
        children = [*services, *(["router"] if router_listen else [])]
        own = identity_configs(self.bus_config.zenoh_config, children)
        launcher = QuietLauncher(
            services, config, router_listen, self.run_dir / "logs", extra_args=extra, child_configs=own
        )
        if namespace != self.bus_config.namespace:  # one log file per service and robot
            suffix = namespace.rsplit("/", 1)[-1]
            for child in launcher.children:
                child.log_path = self.run_dir / "logs" / f"{child.name}-{suffix}.log"
        launcher.start()
        thread = threading.Thread(target=launcher.supervise, name=f"supervise:{namespace}", daemon=True)
        thread.start()
        self.launchers.append(launcher)
        self._threads.append(thread)

    def restarts(self) -> int:
        """How many children the launchers restarted (services that died during the run)."""
        return sum(child.restarts for launcher in self.launchers for child in launcher.children)

    def stop(self) -> None:
        """Stop every child this stack started (services first, the router last)."""
        router_launchers = [la for la in self.launchers if any(c.name == "router" for c in la.children)]
        for launcher in [*(la for la in self.launchers if la not in router_launchers), *router_launchers]:
            launcher.stop()
        for thread in self._threads:
            thread.join(2.0)
        for launcher in [*(la for la in self.launchers if la not in router_launchers), *router_launchers]:
            launcher.shutdown()
        self.launchers.clear()
        self._threads.clear()


def alive_services(view: Bus, timeout_s: float = 0.5) -> set[str]:
    """The services with a liveliness token in the view's own namespace (not its sub-namespaces)."""
    return {entry["service"] for entry in view.alive(timeout_s) if "/" not in entry["service"]}


def duplicated_tokens(tokens: list[dict[str, str]]) -> dict[str, list[str]]:
    """The services with more than one liveliness token among ``tokens``: service -> their keys."""
    by_service: dict[str, set[str]] = {}
    for entry in tokens:
        by_service.setdefault(entry["service"], set()).add(entry["key"])
    return {service: sorted(found) for service, found in by_service.items() if len(found) > 1}


def _refuse_duplicates(view: Bus, namespace: str) -> list[dict[str, str]]:
    """Give a service showing two tokens ``DUPLICATE_GRACE_S`` to lose one (a restart's old token); the
    tokens then, or :class:`DuplicateService` naming both."""
    deadline = time.monotonic() + DUPLICATE_GRACE_S
    while True:
        tokens = alive_in(view, namespace)
        duplicates = duplicated_tokens(tokens)
        if not duplicates:
            return tokens
        if time.monotonic() > deadline:
            service, keys_found = next(iter(sorted(duplicates.items())))
            raise DuplicateService(namespace, service, keys_found)
        time.sleep(0.5)


def alive_in(bus: Bus, namespace: str, timeout_s: float = 0.5) -> list[dict[str, str]]:
    """The liveliness tokens in ``namespace`` (only that namespace, not its sub-namespaces)."""
    return [entry for entry in bus.view(namespace).alive(timeout_s) if "/" not in entry["service"]]
