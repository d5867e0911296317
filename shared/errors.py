"""Errors that cross the bus, and the ones a caller meets when nothing answers."""

from __future__ import annotations

from typing import Any

from graspling.shared.messages import ErrorReply

BAD_REQUEST = "bad_request"
UNREACHABLE = "unreachable"
NOT_READY = "not_ready"
NOT_FOUND = "not_found"
TIMEOUT = "timeout"
FAILED = "failed"
BUSY = "busy"  # another owner holds the arm's lease (icub/right_arm/lease); the message names it
INTERNAL = "internal"


class RpcError(Exception):
    """A structured error an rpc answered: ``code`` (see ErrorReply), ``message``, offending ``field``.

    A handler raises it to answer an error; a caller catches it from :meth:`Bus.call`.
    """

    def __init__(self, code: str, message: str, field: str | None = None) -> None:
        super().__init__(f"{code}: {message}" + (f" (field {field})" if field else ""))
        self.code = code
        self.message = message
        self.field = field

    def to_reply(self) -> ErrorReply:
        """This error as the message that travels on the bus."""
        return ErrorReply(code=self.code, message=self.message, field=self.field)

    @classmethod
    def from_reply(cls, reply: ErrorReply) -> RpcError:
        """The exception for an ErrorReply received from a service."""
        return cls(reply.code, reply.message, reply.field)


class CallFailed(Exception):
    """An rpc got no answer at all: base of :class:`RpcTimeout` and :class:`RpcUnavailable`."""


class RpcTimeout(CallFailed):
    """A responder exists but gave no reply within the timeout."""


class RpcUnavailable(CallFailed):
    """No service answers this key (not running, or not reachable through the router)."""


# -- issue 20: the bus refuses what it cannot trust --------------------------------------------------------
OVERSIZED = "oversized"  # a reply bigger than its key's max_bytes (an oversized request is a bad_request)
DUPLICATE_SERVER = "duplicate_server"


class DuplicateServer(Exception):
    """Two servers answered one rpc: only a key's owner may speak for it, so the caller refuses to go on.

    Not an :class:`RpcError` (no handler may take it for a refusal and carry on) nor a :class:`CallFailed`
    (waiting for the service would not mend it). ``servers`` names each replier (its zenoh id, and what
    the liveliness tokens tell).
    """

    code = DUPLICATE_SERVER

    def __init__(self, key: str, servers: list[str], note: str = "") -> None:
        named = " and ".join(servers) + (f"; {note}" if note else "")
        super().__init__(f"{DUPLICATE_SERVER}: {len(servers)} servers answer {key}: {named}")
        self.key = key
        self.servers = servers


class RouterLost(CallFailed):
    """An rpc got no answer and the session has no router (nor any peer) left: the router is gone, not the
    key's owner. ``endpoint`` is where the session was told to find it."""

    def __init__(self, key: str, endpoint: str) -> None:
        super().__init__(f"the router at {endpoint} is lost during {key}")
        self.key = key
        self.endpoint = endpoint


def error_document(code: str, message: str, **details: Any) -> dict[str, Any]:
    """The failure document a command prints under ``--json``: ``{"error": {"code", "message", …}}``.

    ``code`` names the kind of failure (``no_router``, ``bad_file``, ``usage``, …, or a service's own error
    code), ``message`` is the one line a person reads on stderr.
    """
    return {"error": {"code": code, "message": message, **details}}
