"""Contract checks: hold a *live* implementation of graspling's keys against the key table.

    graspling bus check                      # every alive service in the namespace
    graspling bus check --service icub-sim   # one service (a simulator today, a hardware bridge later)

For every key a service owns:
- a publication must deliver valid messages of its declared type at its declared rate (from the
  publisher's stamps) with no malformed samples;
- an rpc must answer malformed requests (garbage bytes, another schema, a wrong field type, an empty
  payload) with a structured ``bad_request`` error within its timeout, and answer the valid probe
  requests in PROBES with a reply of its declared type or a structured error — never silence.
The service's liveliness token must name the contract version this table declares.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from graspling.shared import codec, keys
from graspling.shared import messages as m
from graspling.shared.bus import Bus, request_raw
from graspling.shared.errors import BAD_REQUEST, CallFailed, RpcError
from graspling.shared.keys import AnyKey, Kind

RATE_TOLERANCE = 0.98  # a publication passes at >= 98 % of its declared rate (window edges)

CHECK_OWNER = "graspling-bus-check"  # the checker's id on the arm's lease; its last probe releases it

# Valid requests that are safe to send to a live robot (they move nothing). A service issue that adds
# keys adds its probes here; keys with no probe are still checked against malformed requests.
PROBES: dict[str, list[Callable[[], Any]]] = {
    keys.WORLD_OBJECTS.path: [m.Empty],
    keys.WORLD_GEOMETRY.path: [m.Empty],
    keys.WORLD_TRUTH.path: [m.Empty],
    keys.KINECT_TF.path: [m.Empty],
    keys.KINECT_TF_TRUTH.path: [m.Empty],
    keys.KINECT_SNAPSHOT.path: [lambda: m.SnapshotRequest(min_scene_seq=0, timeout_s=2.0)],
    keys.FEATURES.path: [lambda: m.FeaturesRequest(min_scene_seq=0, timeout_s=2.0)],
    keys.WORLD_PLACE.path: [lambda: m.PlaceRequest(object="no-such-object", x=-0.3, y=0.1)],
    # out of reach: refused before any motion (busy instead while another owner holds the arm)
    keys.ARM_REACH.path: [lambda: m.ReachRequest(target=np.array([5.0, 5.0, 5.0]), style="side", owner=CHECK_OWNER)],
    keys.ARM_LEASE.path: [
        lambda: m.LeaseRequest(action="status"),
        lambda: m.LeaseRequest(action="release", owner=CHECK_OWNER),  # what the reach probe took
    ],
    keys.LEARNER_PREDICT.path: [
        lambda: m.PredictRequest(run_id="contract-check", style="side", feature_names=["f"], features=np.zeros(1))
    ],
    keys.LEARNER_TRAIN.path: [lambda: m.TrainRequest(run_id="contract-check-empty", style="side", stage="stage1")],
}


@dataclass
class CheckResult:
    service: str
    key: str
    check: str
    passed: bool
    detail: str = ""


@dataclass
class CheckReport:
    namespace: str
    results: list[CheckResult] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return bool(self.results) and all(r.passed for r in self.results)

    def as_json(self) -> dict[str, Any]:
        return {"namespace": self.namespace, "passed": self.passed, "results": [r.__dict__ for r in self.results]}

    def as_text(self) -> str:
        lines = [
            f"{'ok' if r.passed else 'FAIL':<4} {r.service:<13} {r.key:<24} {r.check:<22} {r.detail}"
            for r in self.results
        ]
        lines.append(f"{sum(r.passed for r in self.results)}/{len(self.results)} checks passed")
        return "\n".join(lines)


def malformed_payloads(key: AnyKey) -> dict[str, bytes]:
    """Requests that are wrong in the ways the contract says must be answered with bad_request."""
    request = key.request
    assert request is not None
    other = m.Empty if request is not m.Empty else m.SnapshotRequest
    names = [f.name for f in dataclasses.fields(request)]
    # Every field of the wrong type (a list of a string: no message's fields are all lists of strings, and a
    # plain string would be a valid owner of a motion request); a message without fields gets a schema
    # version that does not exist.
    wrong: dict[str, Any] = {name: ["not-a-valid-value"] for name in names} if names else {"_v": 999}
    return {
        "garbage bytes": b"\xc1\x00\xffnot msgpack at all",
        "empty payload": b"",
        "another schema": codec.encode(other()),
        "wrong field types": codec.pack({"_schema": request.SCHEMA, "_v": request.VERSION, **wrong}),
    }


def check_rpc(bus: Bus, key: AnyKey) -> list[CheckResult]:
    results = []
    for label, payload in malformed_payloads(key).items():
        try:
            request_raw(bus.session, key, bus.namespace, payload, timeout=min(key.timeout_s, 5.0))
            results.append(CheckResult(key.owner, key.path, f"malformed: {label}", False, "answered a result"))
        except RpcError as error:
            ok = error.code == BAD_REQUEST
            results.append(
                CheckResult(key.owner, key.path, f"malformed: {label}", ok, f"{error.code}: {error.message[:60]}")
            )
        except CallFailed as error:
            results.append(CheckResult(key.owner, key.path, f"malformed: {label}", False, str(error)))
    for probe in PROBES.get(key.path, []):
        request = probe()
        try:
            reply = bus.call(key, request)
            ok = type(reply) is key.reply
            results.append(CheckResult(key.owner, key.path, "valid probe", ok, type(reply).__name__))
        except RpcError as error:
            results.append(CheckResult(key.owner, key.path, "valid probe", True, f"structured error {error.code}"))
        except (CallFailed, codec.DecodeError) as error:
            results.append(CheckResult(key.owner, key.path, "valid probe", False, str(error)))
    return results


def check_pub(bus: Bus, key: AnyKey, seconds: float, rate_tolerance: float = RATE_TOLERANCE) -> list[CheckResult]:
    stamps: list[float] = []
    lock = threading.Lock()

    def keep(message: Any) -> None:
        with lock:
            stamps.append(float(getattr(message, "stamp", time.time())))

    subscription = bus.subscribe(key, keep)
    time.sleep(seconds)
    subscription.close()
    results = [
        CheckResult(
            key.owner,
            key.path,
            "valid samples",
            bool(stamps) and subscription.stats.malformed == 0,
            f"{len(stamps)} valid, {subscription.stats.malformed} malformed",
        )
    ]
    if key.rate_hz:
        rate = (len(stamps) - 1) / (max(stamps) - min(stamps)) if len(stamps) > 2 else 0.0
        results.append(
            CheckResult(
                key.owner,
                key.path,
                "rate",
                rate >= key.rate_hz * rate_tolerance,
                f"{rate:.1f} Hz (declared >= {key.rate_hz:g})",
            )
        )
    return results


def run_checks(
    bus: Bus, services: list[str] | None = None, seconds: float = 3.0, rate_tolerance: float = RATE_TOLERANCE
) -> CheckReport:
    """Check every key of the named (default: every alive) services; see the module docstring.
    ``rate_tolerance``: the fraction of its declared rate a publication must reach."""
    report = CheckReport(bus.namespace)
    alive = {entry["service"]: entry for entry in bus.alive()}
    wanted = services or sorted(name for name in alive if name != "router")
    for service in wanted:
        entry = alive.get(service)
        report.results.append(
            CheckResult(
                service,
                keys.ALIVE.path,
                "liveliness token",
                entry is not None and entry["contract"] == str(keys.CONTRACT_VERSION),
                entry["key"] if entry else "no token",
            )
        )
        if entry is None:
            continue
        for key in keys.owned_by(service):
            if key.kind is Kind.RPC:
                report.results.extend(check_rpc(bus, key))
            elif key.kind is Kind.PUB and key.rate_hz:
                report.results.extend(check_pub(bus, key, seconds, rate_tolerance))
    return report
