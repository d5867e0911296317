"""`graspling bus …`: look at a running bus — who is alive, what a key carries, how fast, call an rpc.

graspling bus ls --json
graspling bus echo icub/right_arm/state --count 3
graspling bus hz kinect/points --seconds 10
graspling bus call world/place '{"object": "soup_can", "x": -0.3, "y": 0.15}'
graspling bus contract --markdown

Failures are :class:`CommandFailed` with the exit codes the README states: 1 when nothing answered or
arrived (``no_answer``, ``timeout``, ``no_samples``, ``bad_reply``), 2 for an error reply (the service's
own code), a usage error (``unknown_key``, ``wrong_kind``, ``bad_request``).
"""

from __future__ import annotations

import json
import threading
import time
from dataclasses import dataclass
from typing import Any

from graspling.json_stdout import CommandFailed
from graspling.jsonmsg import payload_from_json, to_json
from graspling.shared import codec, keys
from graspling.shared.bus import Bus, Subscription, request_raw
from graspling.shared.errors import CallFailed, RpcError, RpcTimeout
from graspling.shared.keys import AnyKey, Kind


def list_alive(bus: Bus, timeout_s: float = 1.0) -> list[dict[str, str]]:
    """Every service alive in the bus's namespace (from liveliness tokens)."""
    return bus.alive(timeout_s)


# exit codes of the bus verbs (README, "A tour of the CLI")
NOTHING = 1  # no answer, nothing received
REFUSED = 2  # an error reply, a usage error, no bus to ask


def table_key(path: str) -> AnyKey:
    """The key table's entry for ``path``; ``unknown_key`` naming the listing if there is none."""
    try:
        return keys.by_path(path)
    except KeyError as error:
        raise CommandFailed("unknown_key", str(error.args[0]), REFUSED, key=path) from None


def pub_key(path: str) -> AnyKey:
    """The table's entry for a publication; ``wrong_kind`` for an rpc key."""
    key = table_key(path)
    if key.kind is not Kind.PUB:
        raise CommandFailed("wrong_kind", f"{path} is an {key.kind.value} key, not a publication", REFUSED, key=path)
    return key


def echo(bus: Bus, path: str, count: int, timeout_s: float, raw_arrays: bool) -> list[Any]:
    """Receive up to ``count`` samples of a pub key, as JSON-able data (arrays summarised)."""
    key = pub_key(path)
    got: list[Any] = []
    done = threading.Event()

    def keep(message: Any) -> None:
        if len(got) < count:
            got.append(to_json(message, summarise_arrays=not raw_arrays))
        if len(got) >= count:
            done.set()

    bus.subscribe(key, keep)
    done.wait(timeout_s)
    return got


@dataclass
class RateReport:
    key: str
    samples: int
    seconds: float
    rate_hz: float | None  # from the publisher's stamps: (n - 1) / (last stamp - first stamp)
    arrival_rate_hz: float  # samples / seconds of listening
    dropped: int  # gaps in the publisher's seq
    malformed: int
    declared_hz: float | None
    meets_declared: bool | None


def measure_rate(bus: Bus, path: str, seconds: float) -> RateReport:
    """Listen to a pub key for ``seconds`` and report its rate, drops and malformed samples."""
    key = pub_key(path)
    stamps: list[float] = []
    lock = threading.Lock()

    def keep(message: Any) -> None:
        stamp = getattr(message, "stamp", None)
        with lock:
            stamps.append(stamp if isinstance(stamp, float) else time.time())

    subscription: Subscription[Any] = bus.subscribe(key, keep)
    started = time.monotonic()
    time.sleep(seconds)
    elapsed = time.monotonic() - started
    subscription.close()
    with lock:
        n = len(stamps)
        span = (max(stamps) - min(stamps)) if n > 1 else 0.0
    rate = (n - 1) / span if n > 1 and span > 0 else None
    declared = key.rate_hz
    return RateReport(
        key=path,
        samples=n,
        seconds=round(elapsed, 3),
        rate_hz=round(rate, 2) if rate else None,
        arrival_rate_hz=round(n / elapsed, 2),
        dropped=subscription.stats.dropped,
        malformed=subscription.stats.malformed,
        declared_hz=declared,
        # 1 % slack: a window of exactly periodic stamps measures a hair under the true rate.
        meets_declared=None if declared is None else bool(rate and rate >= 0.99 * declared),
    )


def call_json(bus: Bus, path: str, body_text: str, timeout_s: float | None) -> Any:
    """Call an rpc key with a JSON body (sent as written, so the service judges it); the reply as JSON data.

    Raises :class:`CommandFailed`: the service's own code for its error reply (exit 2, ``reply: true``),
    ``bad_request`` for a body that is not JSON (2), ``no_answer`` / ``timeout`` / ``bad_reply`` (1).
    """
    key = table_key(path)
    if key.kind is not Kind.RPC:
        raise CommandFailed("wrong_kind", f"{path} is a {key.kind.value} key, not an rpc", REFUSED, key=path)
    assert key.request is not None and key.reply is not None, f"{path}: an rpc key without its types"
    try:
        body = json.loads(body_text) if body_text.strip() else {}
    except json.JSONDecodeError as error:
        raise CommandFailed("bad_request", f"the body is not JSON: {error}", REFUSED, key=path) from None
    payload = payload_from_json(body, key.request)
    try:
        reply = request_raw(bus.session, key, bus.namespace, payload, timeout_s)
    except RpcError as error:
        message = f"{path} answered {error.code}: {error.message}"
        raise CommandFailed(error.code, message, REFUSED, key=path, field=error.field, reply=True) from None
    except RpcTimeout as error:
        raise CommandFailed("timeout", str(error), NOTHING, key=path) from None
    except CallFailed as error:  # RpcUnavailable: no service answers the key
        raise CommandFailed("no_answer", str(error), NOTHING, key=path) from None
    try:
        return to_json(codec.decode(reply, key.reply))
    except codec.DecodeError as error:
        message = f"the reply is not a {key.reply.__name__}: {error}"
        raise CommandFailed("bad_reply", message, NOTHING, key=path) from None
