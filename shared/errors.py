"""Errors that cross the bus, and the ones a caller meets when nothing answers."""

from __future__ import annotations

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
