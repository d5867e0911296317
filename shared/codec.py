"""Wire codec: frozen dataclasses <-> msgpack, numpy arrays as a raw-buffer extension type.

Wire format (every payload on every graspling key; see docs/wire-format.md):

* The payload is one msgpack map. Its keys are the message's field names, plus two header keys:
  ``"_schema"`` (the message type's name, e.g. ``"ArmState"``) and ``"_v"`` (its schema version, an int).
  The zenoh encoding of every sample is ``application/msgpack;<schema>@<version>`` as well.
* A numpy array is a msgpack *ext* of type 1 whose data is::

      u8   length L of the dtype string
      L    dtype string, numpy ``dtype.str`` (e.g. ``"<f4"``, ``"|u1"``)
      u8   number of dimensions N
      N*u32 little-endian shape
      ...  the raw C-order bytes of the array

  so a plain client needs nothing but msgpack: ``np.frombuffer(data, dtype, offset=2 + L + 4 * N)``.
* Nested messages are nested maps (without header keys); ``None`` is msgpack nil.

Decoding validates: field types (by msgspec, from the dataclass annotations), array dtype and shape
(from the field's :class:`ArraySpec`), and finiteness of every float (NaN is only allowed in arrays whose
spec says so, e.g. a point cloud's missing returns). Any failure raises :class:`DecodeError`, which carries
the offending field, so a service can answer a structured error instead of crashing.

Arrays are decoded without a copy: msgspec hands the ext data to us as a memoryview into the payload, and
``np.frombuffer`` wraps it. Decoded arrays are therefore read-only.
"""

from __future__ import annotations

import dataclasses
import math
import struct
import typing
from dataclasses import dataclass
from typing import Any, TypeVar

import msgspec
import numpy as np

ARRAY_EXT_CODE = 1
ENCODING_PREFIX = "application/msgpack;"


M = TypeVar("M")


@dataclass(frozen=True, slots=True)
class ArraySpec:
    """Declared dtype and shape of an array field; ``-1`` in the shape means any length on that axis."""

    dtype: str
    shape: tuple[int, ...]
    allow_nan: bool = False

    def check(self, array: np.ndarray, field: str) -> None:
        """Raise :class:`DecodeError` unless ``array`` has this dtype, shape and finiteness."""
        if array.dtype != np.dtype(self.dtype):
            raise DecodeError(f"expected dtype {np.dtype(self.dtype).name}, got {array.dtype.name}", field)
        if len(array.shape) != len(self.shape) or any(
            want not in (-1, got) for want, got in zip(self.shape, array.shape, strict=True)
        ):
            raise DecodeError(f"expected shape {_shape_text(self.shape)}, got {array.shape}", field)
        if not self.allow_nan and array.dtype.kind == "f" and not np.isfinite(array).all():
            raise DecodeError("array holds NaN or infinity", field)


def _shape_text(shape: tuple[int, ...]) -> str:
    return "(" + ", ".join("N" if n == -1 else str(n) for n in shape) + ")"


def array_field(
    dtype: str, shape: tuple[int, ...], *, allow_nan: bool = False, doc: str = ""
) -> Any:
    """A dataclass field holding a numpy array of the given dtype and shape (required, no default)."""
    return dataclasses.field(metadata={"array": ArraySpec(dtype, shape, allow_nan), "doc": doc})


def optional_array_field(dtype: str, shape: tuple[int, ...], *, doc: str = "") -> Any:
    """Like :func:`array_field` but the field may be ``None`` (its default)."""
    return dataclasses.field(default=None, metadata={"array": ArraySpec(dtype, shape), "doc": doc})


class DecodeError(ValueError):
    """A payload that is not a valid message of the expected type; ``field`` names the culprit."""

    def __init__(self, message: str, field: str | None = None) -> None:
        super().__init__(message if field is None else f"{message} (at {field})")
        self.reason = message
        self.field = field


# ---------------------------------------------------------------------------------------------- arrays


def _array_header(array: np.ndarray) -> bytes:
    dtype = array.dtype.str.encode()
    return struct.pack(f"<B{len(dtype)}sB{array.ndim}I", len(dtype), dtype, array.ndim, *array.shape)


def _array_to_ext(array: np.ndarray) -> msgspec.msgpack.Ext:
    array = np.ascontiguousarray(array)
    header = _array_header(array)
    # One pass over the array: copy it straight behind the header in a buffer made for both.
    buffer = np.empty(len(header) + array.nbytes, dtype=np.uint8)
    buffer[: len(header)] = np.frombuffer(header, dtype=np.uint8)
    buffer[len(header) :] = array.reshape(-1).view(np.uint8)
    return msgspec.msgpack.Ext(ARRAY_EXT_CODE, memoryview(buffer))  # type: ignore[arg-type]


def _ext_to_array(code: int, data: memoryview) -> np.ndarray:
    if code != ARRAY_EXT_CODE:
        raise DecodeError(f"unknown msgpack extension type {code}")
    try:
        dtype_len = data[0]
        dtype = np.dtype(bytes(data[1 : 1 + dtype_len]).decode())
        ndim = data[1 + dtype_len]
        shape_at = 2 + dtype_len
        shape = struct.unpack_from(f"<{ndim}I", data, shape_at)
        raw = data[shape_at + 4 * ndim :]
        if dtype.hasobject or len(raw) != dtype.itemsize * math.prod(shape):
            raise ValueError("array bytes do not match dtype and shape")
        return np.frombuffer(raw, dtype=dtype).reshape(shape)
    except (IndexError, ValueError, TypeError, struct.error, UnicodeDecodeError) as error:
        raise DecodeError(f"malformed array extension: {error}") from None


def _enc_hook(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return _array_to_ext(value)
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"cannot encode {type(value).__name__}")


def _dec_hook(target: type, value: Any) -> Any:
    if target is np.ndarray and isinstance(value, np.ndarray):
        return value
    raise TypeError(f"Expected `{target.__name__}`, got `{type(value).__name__}`")  # msgspec adds the path


_encoder = msgspec.msgpack.Encoder(enc_hook=_enc_hook)


# ---------------------------------------------------------------------------------------------- encode


def to_builtins(message: Any) -> dict[str, Any]:
    """The message as a map of its fields (nested messages stay dataclasses; msgspec encodes them)."""
    return {name: getattr(message, name) for name in _field_names(type(message))}


_FIELD_NAMES: dict[type, tuple[str, ...]] = {}


def _field_names(message_type: type) -> tuple[str, ...]:
    names = _FIELD_NAMES.get(message_type)
    if names is None:
        names = _FIELD_NAMES[message_type] = tuple(f.name for f in dataclasses.fields(message_type))
    return names


LARGE_ARRAY_BYTES = 1 << 16  # top-level arrays from this size on are written by _encode_large


def encode(message: Any) -> bytes:
    """Encode a message (a frozen dataclass with SCHEMA and VERSION) into its msgpack payload."""
    message_type = type(message)
    if message_type in _HAS_ARRAYS_CACHE and not _HAS_ARRAYS_CACHE[message_type]:
        return _with_header(_encoder.encode(message), message_type)
    body = to_builtins(message)
    if any(isinstance(value, np.ndarray) and value.nbytes >= LARGE_ARRAY_BYTES for value in body.values()):
        body["_schema"] = message_type.SCHEMA
        body["_v"] = message_type.VERSION
        return _encode_large(body)
    _HAS_ARRAYS_CACHE.setdefault(message_type, _may_hold_large_arrays(message_type))
    return _with_header(_encoder.encode(message), message_type)


_HAS_ARRAYS_CACHE: dict[type, bool] = {}
_HEADER_SUFFIX: dict[type, bytes] = {}


def _may_hold_large_arrays(message_type: type) -> bool:
    """Whether a top-level field is an array with no fixed small size (so it may need _encode_large)."""
    for _name, spec, _kind in _field_checks(message_type):
        if spec is not None and (-1 in spec.shape or math.prod(spec.shape) * np.dtype(spec.dtype).itemsize
                                 >= LARGE_ARRAY_BYTES):
            return True
    return False


def _with_header(encoded: bytes, message_type: type) -> bytes:
    """Add the ``_schema`` and ``_v`` entries to msgspec's encoding of a dataclass (a msgpack map).

    msgspec encodes a dataclass in C, five times faster than building a dict first; the two header
    entries go at the end of the map, and the map's entry count in front is raised by two.
    """
    suffix = _HEADER_SUFFIX.get(message_type)
    if suffix is None:
        suffix = _HEADER_SUFFIX[message_type] = (_encoder.encode("_schema") + _encoder.encode(message_type.SCHEMA)  # type: ignore[attr-defined]
                                                 + _encoder.encode("_v") + _encoder.encode(message_type.VERSION))  # type: ignore[attr-defined]
    first = encoded[0]
    if 0x80 <= first <= 0x8F:
        count, rest = first & 0x0F, encoded[1:]
    elif first == 0xDE:
        count, rest = struct.unpack_from(">H", encoded, 1)[0], encoded[3:]
    else:  # 0xdf, a map32: no message has that many fields, but stay correct
        count, rest = struct.unpack_from(">I", encoded, 1)[0], encoded[5:]
    return _map_header(count + 2) + rest + suffix


def _encode_large(body: dict[str, Any]) -> bytes:
    """The same msgpack bytes as ``_encoder.encode(body)``, with one copy of each large array.

    Written by hand because msgspec copies extension data through its own growing buffer, which costs
    two extra passes over a 3.7 MB point cloud at 30 Hz. Here every part is encoded on its own and
    the arrays are copied straight into one buffer of the final size.
    """
    parts: list[bytes | np.ndarray] = [_map_header(len(body))]
    for name, value in body.items():
        parts.append(_encoder.encode(name))
        if isinstance(value, np.ndarray) and value.nbytes >= LARGE_ARRAY_BYTES:
            array = np.ascontiguousarray(value)
            header = _array_header(array)
            parts.append(b"\xc9" + struct.pack(">Ib", len(header) + array.nbytes, ARRAY_EXT_CODE) + header)
            parts.append(array)
        else:
            parts.append(_encoder.encode(value))
    # bytes.join copies each part once into a new immutable bytes object: one pass over each array, and
    # zenoh can send bytes without copying them again (a bytearray it would have to copy).
    return b"".join(part.reshape(-1).view(np.uint8).data if isinstance(part, np.ndarray) else part for part in parts)


def _map_header(count: int) -> bytes:
    if count < 16:
        return bytes([0x80 | count])
    if count < 1 << 16:
        return b"\xde" + struct.pack(">H", count)
    return b"\xdf" + struct.pack(">I", count)


def pack(value: Any) -> bytes:
    """Pack plain data (maps, lists, numbers, numpy arrays as the array ext) with no header or checks.

    For probes that must send what a person wrote, right or wrong (``graspling bus call``).
    """
    return _encoder.encode(value)


def encoding_of(message_type: type) -> str:
    """The zenoh encoding string that names a message type: ``application/msgpack;Schema@version``."""
    return f"{ENCODING_PREFIX}{message_type.SCHEMA}@{message_type.VERSION}"  # type: ignore[attr-defined]


# ---------------------------------------------------------------------------------------------- decode


@dataclass(frozen=True, slots=True)
class _Header:
    _schema: str = ""
    _v: int = 0


_header_decoder = msgspec.msgpack.Decoder(_Header, ext_hook=lambda code, data: None)


_DECODERS: dict[type, msgspec.msgpack.Decoder[Any]] = {}


def _decoder_for(message_type: type) -> msgspec.msgpack.Decoder[Any]:
    decoder = _DECODERS.get(message_type)
    if decoder is None:
        decoder = _DECODERS[message_type] = msgspec.msgpack.Decoder(message_type, ext_hook=_ext_to_array,
                                                                    dec_hook=_dec_hook)
    return decoder


def decode(payload: bytes | bytearray | memoryview, message_type: type[M]) -> M:
    """Decode and validate a payload as ``message_type``; raise :class:`DecodeError` on any fault."""
    try:
        header = _header_decoder.decode(payload)
    except (msgspec.DecodeError, msgspec.ValidationError) as error:
        raise DecodeError(f"not a graspling message: {error}") from None
    expected = (message_type.SCHEMA, message_type.VERSION)  # type: ignore[attr-defined]
    if (header._schema, header._v) != expected:
        raise DecodeError(
            f"expected schema {expected[0]}@{expected[1]}, got {header._schema or '?'}@{header._v}",
            "_schema",
        )
    try:
        message: M = _decoder_for(message_type).decode(payload)
    except msgspec.ValidationError as error:
        text = str(error)
        field = text.rsplit("at `", 1)[1].rstrip("`") if "at `" in text else None
        raise DecodeError(text.split(" - at ")[0], field) from None
    except msgspec.DecodeError as error:
        raise DecodeError(f"malformed msgpack: {error}") from None
    validate(message)
    return message


def validate(message: Any, path: str = "$") -> None:
    """Check array specs and finiteness of a (decoded or freshly built) message; raise DecodeError."""
    for name, spec, kind in _field_checks(type(message)):
        value = getattr(message, name)
        where = f"{path}.{name}"
        if value is None:
            continue
        if spec is not None:
            if not isinstance(value, np.ndarray):
                raise DecodeError(f"expected an array, got {type(value).__name__}", where)
            spec.check(value, where)
        elif kind == "float":
            if not math.isfinite(value):
                raise DecodeError("NaN or infinity where a number is required", where)
        elif kind == "floats":
            for index, item in enumerate(value):
                if not math.isfinite(item):
                    raise DecodeError("NaN or infinity where a number is required", f"{where}[{index}]")
        elif kind == "float_map":
            for key, item in value.items():
                if not math.isfinite(item):
                    raise DecodeError("NaN or infinity where a number is required", f"{where}.{key}")
        elif kind == "message":
            validate(value, where)
        elif kind == "messages":
            for index, item in enumerate(value):
                validate(item, f"{where}[{index}]")


_CHECKS: dict[type, tuple[tuple[str, ArraySpec | None, str], ...]] = {}


def _field_checks(message_type: type) -> tuple[tuple[str, ArraySpec | None, str], ...]:
    checks = _CHECKS.get(message_type)
    if checks is None:
        hints = typing.get_type_hints(message_type)
        every = ((f.name, f.metadata.get("array"), _kind(hints[f.name])) for f in dataclasses.fields(message_type))
        checks = _CHECKS[message_type] = tuple(c for c in every if c[1] is not None or c[2] != "other")
    return checks


def _kind(hint: Any) -> str:
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    origin = typing.get_origin(hint)
    if hint is float:
        return "float"
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)) and len(args) == 1:
        return _kind(args[0])
    if origin in (list, tuple) and args and args[0] is float:
        return "floats"
    if origin is dict and len(args) == 2 and args[1] is float:
        return "float_map"
    if dataclasses.is_dataclass(hint):
        return "message"
    if origin in (list, tuple) and args and dataclasses.is_dataclass(args[0]):
        return "messages"
    return "other"
