"""JSON <-> message conversion for people at a terminal (`bus call`, `bus echo`)."""

from __future__ import annotations

import dataclasses
import math
import typing
from typing import Any

import numpy as np

from graspling.shared import codec


def payload_from_json(body: Any, message_type: type[codec.Message]) -> bytes:
    """Encode a JSON body as a payload of ``message_type`` *without* validating it.

    Lists in array fields become arrays of the field's dtype; everything else goes as written, so a
    wrong body reaches the service and comes back as its structured error — which is the point of
    `bus call` as a probe.
    """
    if not isinstance(body, dict):
        return codec.pack(body)
    converted = _convert(body, message_type)
    converted["_schema"] = message_type.SCHEMA
    converted["_v"] = message_type.VERSION
    return codec.pack(converted)


def _convert(body: dict[str, Any], message_type: type) -> dict[str, Any]:
    if not dataclasses.is_dataclass(message_type):
        return body
    hints = typing.get_type_hints(message_type)
    fields = {f.name: f for f in dataclasses.fields(message_type)}
    out: dict[str, Any] = {}
    for name, value in body.items():
        f = fields.get(name)
        spec = f.metadata.get("array") if f is not None else None
        if spec is not None and isinstance(value, list):
            try:
                out[name] = np.asarray(value, dtype=spec.dtype)
            except (ValueError, TypeError):
                out[name] = value
        elif f is not None and isinstance(value, dict):
            out[name] = _convert(value, _dataclass_in(hints[name]) or dict)
        elif f is not None and isinstance(value, list) and (inner := _dataclass_in(hints[name])):
            out[name] = [_convert(item, inner) if isinstance(item, dict) else item for item in value]
        else:
            out[name] = value
    return out


def _dataclass_in(hint: Any) -> type | None:
    """The dataclass a type hint is, or holds as an argument (``list[Pose]``, ``Pose | None``)."""
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        return hint
    for arg in typing.get_args(hint):
        if isinstance(arg, type) and dataclasses.is_dataclass(arg):
            return arg
    return None


def to_json(value: Any, summarise_arrays: bool = False) -> Any:
    """A message (or part of one) as JSON-able data; NaN becomes null, big arrays may be summarised."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: to_json(getattr(value, f.name), summarise_arrays) for f in dataclasses.fields(value)}
    if isinstance(value, np.ndarray):
        if summarise_arrays and value.size > 16:
            finite = value[np.isfinite(value)] if value.dtype.kind == "f" else value.reshape(-1)
            summary: dict[str, Any] = {"array": list(value.shape), "dtype": value.dtype.name}
            if finite.size:
                summary.update(min=float(finite.min()), max=float(finite.max()), mean=float(finite.mean()))
            if value.dtype.kind == "f":
                summary["nan"] = int(value.size - finite.size)
            return summary
        return to_json(value.tolist())
    if isinstance(value, list | tuple):
        return [to_json(item, summarise_arrays) for item in value]
    if isinstance(value, dict):
        return {key: to_json(item, summarise_arrays) for key, item in value.items()}
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
