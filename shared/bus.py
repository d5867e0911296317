"""Bus helpers: one session factory, typed publishers and subscribers, rpc over queryables.

Everything here speaks in key-table entries (:mod:`graspling.shared.keys`) and message dataclasses;
key strings, encodings and QoS come from the table. A service holds one :class:`Bus`::

    from graspling.shared import keys, messages as m
    from graspling.shared.bus import Bus, BusConfig

    with Bus.open(BusConfig(mode="peer", listen=["tcp/127.0.0.1:7447"])) as bus:
        bus.serve(keys.WORLD_OBJECTS, lambda request: m.ObjectCatalog(objects=[]))
        catalog = bus.call(keys.WORLD_OBJECTS, m.Empty())
        second_robot = bus.view("graspling/sim2")  # the same session, another namespace

The typed clients of :mod:`graspling.shared.clients` call a service's keys through a bus.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from functools import cache
from typing import Any, Generic, TypeVar, cast

import zenoh

from graspling.shared import codec, guards, keys
from graspling.shared.errors import (
    BAD_REQUEST,
    INTERNAL,
    DuplicateServer,
    RouterLost,
    RpcError,
    RpcTimeout,
    RpcUnavailable,
)
from graspling.shared.keys import AnyKey, Key, Kind, QoS, ReplyT, RequestT
from graspling.shared.latest import Latest as Latest  # re-exported: it was born here
from graspling.shared.messages import ErrorReply

# re-exported: how a process joins the bus is shared/session.py's, and most code imports it from here
from graspling.shared.session import DEFAULT_ROUTER as DEFAULT_ROUTER
from graspling.shared.session import BusConfig as BusConfig
from graspling.shared.session import open_session as open_session
from graspling.shared.session import resolved as resolved
from graspling.shared.session import zenoh_config as zenoh_config

log = logging.getLogger("graspling.bus")

T = TypeVar("T")
R = TypeVar("R")

_PRIORITIES = {
    "real_time": zenoh.Priority.REAL_TIME,
    "interactive_high": zenoh.Priority.INTERACTIVE_HIGH,
    "interactive_low": zenoh.Priority.INTERACTIVE_LOW,
    "data_high": zenoh.Priority.DATA_HIGH,
    "data": zenoh.Priority.DATA,
    "data_low": zenoh.Priority.DATA_LOW,
    "background": zenoh.Priority.BACKGROUND,
}


@cache
def _encoding(message_type: type) -> zenoh.Encoding:
    return zenoh.Encoding(codec.encoding_of(message_type))


@cache
def _qos_kwargs(qos: QoS) -> dict[str, Any]:
    return {
        "congestion_control": zenoh.CongestionControl.BLOCK if qos.block else zenoh.CongestionControl.DROP,
        "priority": _PRIORITIES[qos.priority],
        "express": qos.express,
    }


# ---------------------------------------------------------------------------------------- publishing


class Publisher(Generic[T]):
    """Publishes one key's messages; each put validates (no NaN, right shapes) and encodes."""

    def __init__(self, session: zenoh.Session, key: AnyKey, namespace: str) -> None:
        assert key.kind is Kind.PUB and key.message is not None, f"{key.path} is not a pub key"
        self.key = key
        self.key_expr = key.under(namespace)
        self._message_type: type = key.message
        self._encoding = _encoding(key.message)
        self._publisher = session.declare_publisher(
            self.key_expr,
            encoding=self._encoding,
            reliability=zenoh.Reliability.RELIABLE if key.qos.reliable else zenoh.Reliability.BEST_EFFORT,
            **_qos_kwargs(key.qos),
        )
        self.published = 0
        self._buffer = bytearray()  # payloads with large arrays are written here, frame after frame
        self._lock = threading.Lock()

    def put(self, message: T) -> None:
        """Validate, encode and publish one message of this key's type."""
        if type(message) is not self._message_type:
            raise TypeError(f"{self.key.path} carries {self._message_type.__name__}, not {type(message).__name__}")
        codec.validate(message)
        with self._lock:  # the buffer of large payloads is reused: one put at a time
            self._publisher.put(codec.encode_reusing(message, self._buffer))
            self.published += 1

    def has_subscribers(self) -> bool:
        """Whether any subscriber matches this key now (zenoh's matching status)."""
        return bool(getattr(self._publisher.matching_status, "matching", False))

    def close(self) -> None:
        self._publisher.undeclare()


@dataclass
class SubscriptionStats:
    """What a subscriber saw: samples decoded, malformed ones, oversized ones (dropped unread: bigger than
    the key's ``max_bytes``), and gaps in the publisher's ``seq``."""

    received: int = 0
    malformed: int = 0
    oversized: int = 0
    dropped: int = 0  # samples the publisher numbered but this subscriber never got
    last_seq: int | None = None
    last_error: str | None = None


class Subscription(Generic[T]):
    """Decodes one key's samples and hands them to a callback; counts malformed and dropped samples.

    The callback runs on zenoh's receive thread: keep it short (store the message, signal a
    condition). :class:`Latest` is the usual callback for consumers that only want the newest.
    """

    def __init__(
        self,
        session: zenoh.Session,
        key: AnyKey,
        namespace: str,
        callback: Callable[[T], None],
        key_expr: str | None = None,
    ) -> None:
        assert key.kind is Kind.PUB and key.message is not None, f"{key.path} is not a pub key"
        self.key = key
        self.stats = SubscriptionStats()
        self._callback = callback
        self._type: type = key.message
        self._subscriber = session.declare_subscriber(key_expr or key.under(namespace), self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        problem = guards.oversize_problem(len(sample.payload), self.key)
        if problem is not None:
            self.stats.oversized += 1
            self.stats.last_error = problem
            if guards.should_log(self.stats.oversized):
                log.warning("oversized sample on %s (%d so far): %s", self.key.path, self.stats.oversized, problem)
            return
        try:
            message: Any = codec.decode(sample.payload.to_bytes(), self._type)
        except codec.DecodeError as error:
            self.stats.malformed += 1
            self.stats.last_error = str(error)
            if guards.should_log(self.stats.malformed):
                log.warning("malformed sample on %s (%d so far): %s", self.key.path, self.stats.malformed, error)
            return
        self.stats.received += 1
        seq = getattr(message, "seq", None)
        if isinstance(seq, int):
            last = self.stats.last_seq
            if last is not None and seq > last + 1:
                self.stats.dropped += seq - last - 1
            self.stats.last_seq = seq
        try:
            self._callback(message)
        except Exception:
            log.exception("subscriber callback for %s failed", self.key.path)

    def close(self) -> None:
        self._subscriber.undeclare()


class RawSubscription:
    """Hands one key's payloads undecoded, with their arrival time in ns, to a callback (a recorder).

    The callback runs on zenoh's receive thread and gets the payload's bytes (one copy, as
    :class:`Subscription` pays): keep it short and do any heavy work on a thread of your own. A payload
    bigger than the key's ``max_bytes`` is counted in ``oversized`` and not handed on: a recording keeps
    what the services were given, and nothing a conforming publisher sends is that big.
    """

    def __init__(
        self, session: zenoh.Session, key: AnyKey, namespace: str, callback: Callable[[bytes, int], None]
    ) -> None:
        assert key.kind is Kind.PUB, f"{key.path} is not a pub key"
        self.key = key
        self.received = 0
        self.oversized = 0
        self._callback = callback
        self._subscriber = session.declare_subscriber(key.under(namespace), self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        arrived_ns = time.time_ns()
        problem = guards.oversize_problem(len(sample.payload), self.key)
        if problem is not None:
            self.oversized += 1
            if guards.should_log(self.oversized):
                log.warning("oversized sample on %s not recorded (%d): %s", self.key.path, self.oversized, problem)
            return
        self.received += 1
        try:
            self._callback(sample.payload.to_bytes(), arrived_ns)
        except Exception:
            log.exception("raw subscriber callback for %s failed", self.key.path)

    def close(self) -> None:
        self._subscriber.undeclare()


# ----------------------------------------------------------------------------------------------- rpc


def _error_payload(error: RpcError) -> bytes | bytearray:
    reply: ErrorReply = error.to_reply()
    return codec.encode_payload(reply)


class Server:
    """Answers one rpc key: decodes the request, calls the handler on its own worker thread, replies.

    Queries are handled one at a time in arrival order (a robot does one motion at a time); different
    keys have different workers. Malformed requests, and requests bigger than the key's ``max_bytes``
    (refused unread, counted in ``oversized``), are answered ``bad_request`` without reaching the
    handler; a handler's :class:`RpcError` becomes a structured error reply; any other exception is
    logged and answered ``internal`` — the service stays up.
    """

    def __init__(
        self, session: zenoh.Session, key: AnyKey, namespace: str, handler: Callable[[Any], Any], queue_limit: int = 256
    ) -> None:
        assert key.kind is Kind.RPC and key.request is not None and key.reply is not None, (
            f"{key.path} is not an rpc key"
        )
        self.key = key
        self.key_expr = key.under(namespace)
        # plain ``type``: mypy does not count ``type[Any]`` as hashable for the cached _encoding
        self._request_type = cast(type, key.request)
        self._reply_type = cast(type, key.reply)
        self.handled = 0
        self.errors = 0
        self.oversized = 0
        self._handler = handler
        self._reply_encoding = _encoding(self._reply_type)
        self._error_encoding = _encoding(ErrorReply)
        self._closing = False
        # zenoh's own channel hands queries to the worker: its blocking recv releases the GIL and
        # wakes faster than a Python queue (measured: ~40 us less per call).
        self._queryable = session.declare_queryable(
            self.key_expr, zenoh.handlers.FifoChannel(queue_limit), complete=True
        )
        self._session = session
        self._worker = threading.Thread(target=self._work, name=f"rpc:{key.path}", daemon=True)
        self._worker.start()

    def _work(self) -> None:
        while True:
            try:
                query = self._queryable.recv()
            except Exception:  # the queryable was undeclared
                return
            if self._closing:
                query.drop()
                return
            self._answer(query)

    def _answer(self, query: zenoh.Query) -> None:
        try:
            problem = guards.oversize_problem(len(query.payload) if query.payload is not None else 0, self.key)
            if problem is not None:
                self.oversized += 1
                raise RpcError(BAD_REQUEST, problem)
            payload = query.payload.to_bytes() if query.payload is not None else b""
            try:
                request: Any = codec.decode(payload, self._request_type)
            except codec.DecodeError as error:
                raise RpcError(BAD_REQUEST, error.reason, error.field) from None
            reply = self._handler(request)
            if type(reply) is not self._reply_type:
                raise TypeError(f"handler returned {type(reply).__name__}, key declares {self._reply_type.__name__}")
            codec.validate(reply)
            query.reply(self.key_expr, codec.encode_payload(reply), encoding=self._reply_encoding)
            self.handled += 1
        except RpcError as error:
            self._reply_error(query, error)
        except Exception as error:  # a bug in a handler must not take the service down
            log.exception("rpc %s failed", self.key.path)
            self._reply_error(query, RpcError(INTERNAL, f"{type(error).__name__}: {error}"))
        finally:
            query.drop()

    def _reply_error(self, query: zenoh.Query, error: RpcError) -> None:
        self.errors += 1
        try:
            query.reply_err(_error_payload(error), encoding=self._error_encoding)
        except Exception:
            log.exception("could not send the error reply on %s", self.key.path)

    def close(self, timeout_s: float = 1.0) -> None:
        """Stop the worker, then undeclare (zenoh forbids undeclaring while recv() waits)."""
        self._closing = True
        if self._worker.is_alive():
            # Wake the worker's recv() with a query of our own; it sees _closing and leaves.
            with contextlib.suppress(Exception):
                for _ in self._session.get(self.key_expr, timeout=timeout_s):
                    break
            self._worker.join(timeout_s)
        with contextlib.suppress(Exception):
            self._queryable.undeclare()


def call(
    session: zenoh.Session,
    key: Key[RequestT, ReplyT],
    namespace: str,
    request: RequestT,
    timeout: float | None = None,
    every_server: bool = False,
) -> ReplyT:
    """Call an rpc key and return its decoded reply.

    Raises :class:`RpcError` for a structured error answer, :class:`RpcTimeout` when a responder
    exists but did not answer in time, :class:`RpcUnavailable` when nothing answers the key,
    :class:`RouterLost` when nothing answered because the session lost its router, and (with
    ``every_server``) :class:`DuplicateServer` when two servers answered.
    """
    assert key.kind is Kind.RPC and key.request is not None and key.reply is not None, f"{key.path} is not an rpc key"
    if type(request) is not key.request:
        raise TypeError(f"{key.path} takes {key.request.__name__}, not {type(request).__name__}")
    codec.validate(request)
    reply = request_raw(session, key, namespace, codec.encode_payload(request), timeout, every_server)
    return codec.decode(reply, key.reply)


def request_raw(
    session: zenoh.Session,
    key: AnyKey,
    namespace: str,
    payload: bytes | bytearray,
    timeout: float | None = None,
    every_server: bool = False,
) -> bytes:
    """Send an already-encoded request to an rpc key; return the reply's payload bytes.

    Raises like :func:`call`. Without ``every_server`` the query goes to the best-matching server and its
    first reply is the answer (zenoh ends the stream with its own "Timeout" error only after the
    deadline, so reading stops there). With it, every server of the key is asked (``QueryTarget.ALL``)
    and the stream is read to its end, which zenoh closes as soon as each server has replied (one server
    costs no wait); replies from two zenoh ids raise :class:`DuplicateServer`. A reply bigger than the
    key's ``max_bytes`` is refused unread (``RpcError`` ``oversized``).
    """
    timeout_s = key.timeout_s if timeout is None else timeout
    request_type = cast(type, key.request)
    started = time.monotonic()
    replies = session.get(
        key.under(namespace),
        payload=payload,
        encoding=_encoding(request_type),
        timeout=timeout_s,
        target=zenoh.QueryTarget.ALL if every_server else zenoh.QueryTarget.BEST_MATCHING,
        consolidation=zenoh.ConsolidationMode.NONE,
        **_qos_kwargs(key.qos),
    )
    answers: list[tuple[zenoh.Reply, ErrorReply | None]] = []
    for reply in replies:
        error = None if reply.ok is not None else guards.service_error(reply)
        if reply.ok is None and error is None:
            break  # zenoh's own error (its timeout), not a service's answer
        answers.append((reply, error))
        if not every_server:
            break
    if every_server:
        repliers = sorted({str(reply.replier_id.zid) for reply, _ in answers if reply.replier_id is not None})
        if len(repliers) > 1:
            named = [f"zenoh id {zid}" for zid in repliers]
            raise DuplicateServer(key.path, named, guards.owner_tokens(session, namespace, key))
    if answers:
        return guards.reply_payload(key, *answers[0])
    router = guards.lost_router(session)
    if router is not None:
        raise RouterLost(key.path, router)
    if time.monotonic() - started >= timeout_s * 0.9:
        raise RpcTimeout(f"{key.path}: no reply within {timeout_s:g} s")
    raise RpcUnavailable(f"{key.path}: no service answers {key.under(namespace)}")


# ----------------------------------------------------------------------------------------------- Bus


class Bus:
    """One zenoh session under one namespace; everything declared through it is closed with it."""

    def __init__(
        self, session: zenoh.Session, namespace: str = keys.DEFAULT_NAMESPACE, owns_session: bool = True
    ) -> None:
        self.session = session
        self.namespace = namespace
        self._owns_session = owns_session
        self._declared: list[Any] = []
        self._views: dict[str, Bus] = {}
        self._lock = threading.Lock()
        self._servers_checked: set[str] = set()  # rpc keys whose first call found one server only

    @classmethod
    def open(cls, config: BusConfig) -> Bus:
        """Open a session for ``config`` and wrap it."""
        return cls(open_session(config), config.namespace)

    def __enter__(self) -> Bus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def view(self, namespace: str) -> Bus:
        """This bus's session under another namespace (a second robot's ``graspling/sim2``).

        The view shares the session: opening one costs nothing, asking again for the same namespace gives
        the same view, and what is declared through a view is closed with this bus.
        """
        if namespace == self.namespace:
            return self
        with self._lock:
            view = self._views.get(namespace)
            if view is None:
                view = self._views[namespace] = Bus(self.session, namespace, owns_session=False)
            return view

    def _keep(self, thing: T) -> T:
        with self._lock:
            self._declared.append(thing)
        return thing

    def publisher(self, key: AnyKey) -> Publisher[Any]:
        """A publisher for a pub key of the table."""
        return self._keep(Publisher(self.session, key, self.namespace))

    def subscribe(self, key: AnyKey, callback: Callable[[Any], None]) -> Subscription[Any]:
        """Subscribe to a pub key; ``callback`` gets decoded, validated messages."""
        return self._keep(Subscription(self.session, key, self.namespace, callback))

    def subscribe_raw(self, key: AnyKey, callback: Callable[[bytes, int], None]) -> RawSubscription:
        """Subscribe to a pub key's payload bytes, undecoded: ``callback(payload, arrived_ns)``."""
        return self._keep(RawSubscription(self.session, key, self.namespace, callback))

    def latest(self, key: AnyKey) -> tuple[Latest[Any], Subscription[Any]]:
        """Subscribe and keep the newest message: returns the holder and the subscription (its stats)."""
        holder: Latest[Any] = Latest()
        return holder, self.subscribe(key, holder)

    def serve(self, key: AnyKey, handler: Callable[[Any], Any]) -> Server:
        """Answer an rpc key with ``handler(request) -> reply`` (raise RpcError for an error reply)."""
        return self._keep(Server(self.session, key, self.namespace, handler))

    def call(self, key: Key[RequestT, ReplyT], request: RequestT, timeout: float | None = None) -> ReplyT:
        """Call an rpc key; see :func:`call` for what it raises.

        The first call of each key through this bus (this namespace's view) asks every server of the key
        and raises :class:`DuplicateServer` if two answer; once one server alone has answered, later calls
        go to the best-matching server only.
        """
        first = key.path not in self._servers_checked
        try:
            reply = call(self.session, key, self.namespace, request, timeout, every_server=first)
        except RpcError:
            self._servers_checked.add(key.path)  # one server answered, with an error
            raise
        self._servers_checked.add(key.path)
        return reply

    def declare_alive(self, service: str, version: str) -> zenoh.LivelinessToken:
        """Declare this process's liveliness token ``@{ns}/alive/{service}/{version}/c{contract}``."""
        return self._keep(self.session.liveliness().declare_token(keys.alive_key(self.namespace, service, version)))

    def alive(self, timeout_s: float = 1.0) -> list[dict[str, str]]:
        """The services whose liveliness tokens are visible now, parsed from their keys."""
        found = []
        for reply in self.session.liveliness().get(keys.alive_pattern(self.namespace), timeout=timeout_s):
            if reply.ok is None:
                continue
            found.append(parse_alive_key(str(reply.ok.key_expr), self.namespace))
        return sorted(found, key=lambda entry: entry["service"])

    def close(self) -> None:
        """Undeclare everything declared through this bus, then close the session if it owns it."""
        with self._lock:
            declared, self._declared = self._declared, []
            views, self._views = list(self._views.values()), {}
        for view in views:
            view.close()
        for thing in reversed(declared):
            try:
                if isinstance(thing, zenoh.LivelinessToken):
                    thing.undeclare()
                else:
                    thing.close()
            except Exception:
                log.debug("closing %r failed", thing, exc_info=True)
        if self._owns_session:
            self.session.close()


def parse_alive_key(key_expr: str, namespace: str) -> dict[str, str]:
    """Split ``@{ns}/alive/{service}/{version}/c{contract}`` into its parts."""
    prefix = f"@{namespace}/alive/"
    rest = key_expr[len(prefix) :] if key_expr.startswith(prefix) else key_expr
    parts = rest.split("/")
    service = parts[0] if parts else rest
    version = parts[1] if len(parts) > 1 else "?"
    contract = parts[2][1:] if len(parts) > 2 and parts[2].startswith("c") else "?"
    return {"service": service, "version": version, "contract": contract, "key": key_expr}


@contextmanager
def temporary_bus(config: BusConfig) -> Iterator[Bus]:
    """A bus for one command (CLI verbs, tests): opened, yielded, closed."""
    bus = Bus.open(config)
    try:
        yield bus
    finally:
        bus.close()
