"""What the bus refuses to trust, and how it names what went wrong (issue 20).

* **Payload limits**: every key declares ``max_bytes``, the largest payload it carries either way. The bus
  checks a sample's, a request's or a reply's length against it *before* decoding (``len(payload)`` costs
  nothing; ``to_bytes()`` would copy the garbage first). zenoh's own reassembly is bounded by
  :data:`MAX_MESSAGE_BYTES` (``transport/link/rx/max_message_size``): a router or a service drops a bigger
  message before it is ever put together, so a 30 MB sample costs no one 30 MB.
* **One owner per key**: the first call of a key per :class:`~graspling.shared.bus.Bus` asks every
  queryable (``QueryTarget.ALL``); replies from two zenoh ids mean two servers speak for the key, which
  :func:`duplicate_servers` names.
* **A lost router**: a call that got no answer from a session that has no router (nor peer) left is the
  router's loss, not the key owner's: :func:`lost_router` says where the router was.
"""

from __future__ import annotations

import logging
import threading

import zenoh

from graspling.shared import codec, keys
from graspling.shared.errors import OVERSIZED, RpcError
from graspling.shared.keys import AnyKey
from graspling.shared.messages import ErrorReply

log = logging.getLogger("graspling.bus")

MIB = 1024 * 1024
# zenoh's default is 1 GiB. 8 MiB is twice the largest max_bytes of the key table (kinect/points and
# kinect/snapshot: 4 MiB for a 3.69 MB frame), so no legal payload comes near it.
MAX_MESSAGE_BYTES = 8 * MIB
ZENOH_DEFAULT_MAX_MESSAGE_BYTES = 1 << 30

_connect_lock = threading.Lock()
_connect_of: dict[str, list[str]] = {}  # session zid -> the endpoints it was told to connect to


def oversize_problem(size: int, key: AnyKey) -> str | None:
    """Why a payload of ``size`` bytes is refused on ``key``, or None when it fits."""
    if size > key.max_bytes:
        return f"payload of {size} bytes exceeds the key's {key.max_bytes}"
    return None


def should_log(count: int) -> bool:
    """Log the 1st, 10th, 100th and every 1000th of a repeated problem, not each one."""
    return count in (1, 10, 100) or count % 1000 == 0


def remember_endpoints(session: zenoh.Session, connect: list[str]) -> None:
    """Note where ``session`` looks for its router, for :func:`lost_router`'s message."""
    with _connect_lock:
        _connect_of[str(session.zid())] = list(connect)


def lost_router(session: zenoh.Session) -> str | None:
    """The router's endpoint when ``session`` is connected to nothing (no router, no peer), else None.

    A client reaches everything through its router, so no router means no bus; a peer with neither
    router nor peer is as alone. (zenoh: ``session.info.routers_zid()`` and ``peers_zid()``.)
    """
    try:
        if list(session.info.routers_zid()) or list(session.info.peers_zid()):
            return None
        zid = str(session.zid())
    except Exception:  # a closed session: not the router's fault
        return None
    with _connect_lock:
        endpoints = _connect_of.get(zid)
    return ", ".join(endpoints) if endpoints else "its endpoint"


def owner_tokens(session: zenoh.Session, namespace: str, key: AnyKey) -> str:
    """What the liveliness tokens say of ``key``'s owner, for a :class:`DuplicateServer` message (a token
    does not tell its session's zenoh id, so the tokens are listed beside the repliers' ids)."""
    tokens: list[str] = []
    try:
        for reply in session.liveliness().get(keys.alive_pattern(namespace), timeout=1.0):
            if reply.ok is not None and f"/alive/{key.owner}/" in str(reply.ok.key_expr):
                tokens.append(str(reply.ok.key_expr))
    except Exception:
        log.debug("could not list the liveliness tokens", exc_info=True)
    if not tokens:
        return f"no {key.owner} liveliness token is visible"
    return f"{key.owner}'s liveliness tokens: {', '.join(sorted(tokens))}"


class Counter:
    """A thread-safe count, for the problems no one subscription or server owns."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.value = 0

    def add(self) -> int:
        with self._lock:
            self.value += 1
            return self.value


OVERSIZED_REPLIES = Counter()  # rpc replies refused for exceeding their key's max_bytes, in this process


def service_error(reply: zenoh.Reply) -> ErrorReply | None:
    """The structured error a server answered, or None for zenoh's own error (its timeout)."""
    if reply.err is None:
        return None
    try:
        return codec.decode(reply.err.payload.to_bytes(), ErrorReply)
    except codec.DecodeError:
        return None


def reply_payload(key: AnyKey, reply: zenoh.Reply, error: ErrorReply | None) -> bytes:
    """A server's reply as a call's result: its payload's bytes (refused unread, ``RpcError``
    ``oversized``, when bigger than the key's ``max_bytes``), or its structured error raised."""
    if error is not None:
        raise RpcError.from_reply(error)
    sample = reply.ok
    assert sample is not None, "a reply is ok or an error"
    problem = oversize_problem(len(sample.payload), key)
    if problem is not None:
        OVERSIZED_REPLIES.add()
        log.warning("oversized reply on %s refused: %s", key.path, problem)
        raise RpcError(OVERSIZED, f"the reply's {problem}")
    answer: bytes = sample.payload.to_bytes()
    return answer
