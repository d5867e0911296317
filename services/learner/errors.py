"""The exception the learner's logic raises for a request it cannot serve.

It is the bus's own structured error (:class:`graspling.shared.errors.RpcError`, a plain exception that
imports nothing of zenoh), so the service's rpc handlers let it through and the caller receives
``code``, ``message`` and ``field`` as an ErrorReply.
"""

from __future__ import annotations

from graspling.shared.errors import RpcError


class LearnerError(RpcError):
    """A structured error: ``code`` as in ErrorReply (bad_request, not_ready, not_found, ...), a message a
    person can act on, and the offending request field when there is one."""
