"""The featurizer's structured failures: plain exceptions the bus adapter turns into error replies."""

from __future__ import annotations


class FeaturizerError(Exception):
    """A frame the featurizer cannot turn into features, and why.

    ``code`` is one of the bus' structured error codes (``bad_request``, ``not_ready``, ``not_found``,
    ``timeout``, ``failed``); ``field`` names the offending input when there is one. The logic raises it;
    ``service.py`` answers it as an ``RpcError`` with the same code, message and field.
    """

    def __init__(self, code: str, message: str, field: str | None = None) -> None:
        super().__init__(message)
        self.code = code
        self.message = message
        self.field = field

    def __repr__(self) -> str:
        return f"FeaturizerError({self.code!r}, {self.message!r}, field={self.field!r})"
