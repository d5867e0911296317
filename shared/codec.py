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
import functools
import math
import struct
import typing
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol, TypeVar

import msgspec
import numpy as np

ARRAY_EXT_CODE = 1
ENCODING_PREFIX = "application/msgpack;"


class Message(Protocol):
    """What the codec needs of a message type: the schema name and version its payloads carry."""

    SCHEMA: ClassVar[str]
    VERSION: ClassVar[int]


M = TypeVar("M", bound=Message)


@dataclass(frozen=True, slots=True)
class ArraySpec:
    """Declared dtype and shape of an array field; ``-1`` in the shape means any length on that axis."""

    dtype: str
    shape: tuple[int, ...]
    allow_nan: bool = False

    def check(self, array: np.ndarray, field: str) -> None:
        """Raise :class:`DecodeError` unless ``array`` has this dtype, shape and finiteness."""
        want = _DTYPES.get(self.dtype)
        if want is None:
            want = _DTYPES[self.dtype] = np.dtype(self.dtype)
        if array.dtype != want:
            raise DecodeError(f"expected dtype {want.name}, got {array.dtype.name}", field)
        shape = array.shape
        if len(shape) != len(self.shape) or any(
            want_n != -1 and want_n != got for want_n, got in zip(self.shape, shape, strict=True)
        ):
            raise DecodeError(f"expected shape {_shape_text(self.shape)}, got {shape}", field)
        # NaN is looked for only where the schema forbids it (measured: np.isfinite(a).all() beats an
        # isfinite(a.sum()) shortcut, 0.26 ms against 0.31-0.77 ms for a 921,600-float cloud).
        if not self.allow_nan and want.kind == "f" and not np.isfinite(array).all():
            raise DecodeError("array holds NaN or infinity", field)


_DTYPES: dict[str, np.dtype[Any]] = {}


def _shape_text(shape: tuple[int, ...]) -> str:
    return "(" + ", ".join("N" if n == -1 else str(n) for n in shape) + ")"


def array_field(dtype: str, shape: tuple[int, ...], *, allow_nan: bool = False, doc: str = "") -> Any:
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
    return msgspec.msgpack.Ext(ARRAY_EXT_CODE, buffer.data)


def _ext_to_array(code: int, data: memoryview) -> np.ndarray:
    if code != ARRAY_EXT_CODE:
        raise DecodeError(f"unknown msgpack extension type {code}")
    try:
        dtype_len = data[0]
        dtype_text = bytes(data[1 : 1 + dtype_len])
        dtype = _EXT_DTYPES.get(dtype_text)
        if dtype is None:
            dtype = np.dtype(dtype_text.decode())
            if len(_EXT_DTYPES) < 64:  # a cache of the few dtypes in use, not of whatever a sender makes up
                _EXT_DTYPES[dtype_text] = dtype
        ndim = data[1 + dtype_len]
        shape_at = 2 + dtype_len
        shape = _shape_struct(ndim).unpack_from(data, shape_at)
        raw = data[shape_at + 4 * ndim :]
        if dtype.hasobject or len(raw) != dtype.itemsize * math.prod(shape):
            raise ValueError("array bytes do not match dtype and shape")
        return np.frombuffer(raw, dtype=dtype).reshape(shape)
    except (IndexError, ValueError, TypeError, struct.error, UnicodeDecodeError) as error:
        raise DecodeError(f"malformed array extension: {error}") from None


_EXT_DTYPES: dict[bytes, np.dtype[Any]] = {}


@functools.cache
def _shape_struct(ndim: int) -> struct.Struct:
    return struct.Struct(f"<{ndim}I")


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
    payload = encode_payload(message)
    return payload if isinstance(payload, bytes) else bytes(payload)


def encode_payload(message: Any) -> bytes | bytearray:
    """Like :func:`encode`, for handing straight to zenoh: small messages come back as a bytearray.

    zenoh copies a bytes and a bytearray alike into its own buffer, so the bus skips the final
    ``bytes()`` copy; for a 64-byte rpc request that is a third of the encoding time.
    """
    message_type = type(message)
    plan = _SMALL_PLANS.get(message_type)
    if plan is not None:
        # msgspec writes a dataclass as a map of all its fields; raise the map's count by two in place
        # and append the two header entries.
        buffer = bytearray()
        _encoder.encode_into(message, buffer)
        if buffer[0] == plan[0]:
            buffer[0] = plan[1]
            buffer += plan[2]
            return buffer
        return _with_header(bytes(buffer), message_type)
    large_plan = _LARGE_PLANS.get(message_type)
    if large_plan is not None:
        return _encode_large(message, large_plan)
    if message_type in _HAS_ARRAYS_CACHE:  # small, but too many fields for the in-place patch
        return _with_header(_encoder.encode(message), message_type)
    _HAS_ARRAYS_CACHE[message_type] = large = _may_hold_large_arrays(message_type)
    count = len(_field_names(message_type))
    suffix = _header_suffix(message_type)
    if large:
        _LARGE_PLANS[message_type] = _LargePlan(
            _map_header(count + 2),
            tuple(
                (name, _encoder.encode(name), name in _array_field_names(message_type))
                for name in _field_names(message_type)
            ),
            suffix,
        )
        return encode_payload(message)
    if count + 2 < 16:  # the map stays a fixmap: one byte, patched in place
        _SMALL_PLANS[message_type] = (0x80 | count, 0x80 | (count + 2), suffix)
    return _with_header(_encoder.encode(message), message_type)


_HAS_ARRAYS_CACHE: dict[type, bool] = {}  # message type -> True when it may hold large arrays
_HEADER_SUFFIX: dict[type, bytes] = {}
# message types that never hold large arrays and have < 14 fields -> (msgspec's fixmap byte, the byte
# with two more entries, the header entries)
_SMALL_PLANS: dict[type, tuple[int, int, bytes]] = {}


@dataclass(frozen=True, slots=True)
class _LargePlan:
    """How to write a message type that may hold large arrays: its map header, its fields (name, the
    name's msgpack, whether it is an array field) in declaration order, and the header entries."""

    map_header: bytes
    fields: tuple[tuple[str, bytes, bool], ...]
    suffix: bytes


_LARGE_PLANS: dict[type, _LargePlan] = {}


def _array_field_names(message_type: type) -> set[str]:
    return {name for name, spec, _kind in _field_checks(message_type) if spec is not None}


def _may_hold_large_arrays(message_type: type) -> bool:
    """Whether a top-level field is an array with no fixed small size (so it may need _encode_large)."""
    for _name, spec, _kind in _field_checks(message_type):
        if spec is not None and (
            -1 in spec.shape or math.prod(spec.shape) * np.dtype(spec.dtype).itemsize >= LARGE_ARRAY_BYTES
        ):
            return True
    return False


def _header_suffix(message_type: type[Message]) -> bytes:
    """The msgpack of the two header entries, ``"_schema": SCHEMA, "_v": VERSION``."""
    suffix = _HEADER_SUFFIX.get(message_type)
    if suffix is None:
        suffix = _HEADER_SUFFIX[message_type] = (
            _encoder.encode("_schema")
            + _encoder.encode(message_type.SCHEMA)
            + _encoder.encode("_v")
            + _encoder.encode(message_type.VERSION)
        )
    return suffix


def _with_header(encoded: bytes, message_type: type[Message]) -> bytes:
    """Add the ``_schema`` and ``_v`` entries to msgspec's encoding of a dataclass (a msgpack map).

    msgspec encodes a dataclass in C, five times faster than building a dict first; the two header
    entries go at the end of the map, and the map's entry count in front is raised by two.
    """
    suffix = _header_suffix(message_type)
    first = encoded[0]
    if 0x80 <= first <= 0x8F:
        count, rest = first & 0x0F, encoded[1:]
    elif first == 0xDE:
        count, rest = struct.unpack_from(">H", encoded, 1)[0], encoded[3:]
    else:  # 0xdf, a map32: no message has that many fields, but stay correct
        count, rest = struct.unpack_from(">I", encoded, 1)[0], encoded[5:]
    return _map_header(count + 2) + rest + suffix


def _encode_large(message: Any, plan: _LargePlan) -> bytes:
    """The same msgpack bytes as msgspec's encoding plus the header, with one copy of each large array.

    Written by hand because msgspec copies extension data through its own growing buffer, which costs
    two extra passes over a 3.7 MB point cloud at 30 Hz. Here every part is encoded on its own and
    ``bytes.join`` copies the arrays straight into one buffer of the final size. (zenoh copies that
    buffer once more into its own, as it does any bytes or bytearray a caller hands it.)
    """
    return b"".join(_large_parts(message, plan)[0])


def _large_parts(message: Any, plan: _LargePlan) -> tuple[list[bytes | memoryview], bool]:
    """The payload's pieces in order (large arrays as views of their memory), and whether any was large."""
    parts: list[bytes | memoryview] = [plan.map_header]
    large = False
    for name, encoded_name, is_array in plan.fields:
        value = getattr(message, name)
        parts.append(encoded_name)
        if is_array and type(value) is np.ndarray and value.nbytes >= LARGE_ARRAY_BYTES:
            array = np.ascontiguousarray(value)
            header = _array_header(array)
            parts.append(b"\xc9" + struct.pack(">Ib", len(header) + array.nbytes, ARRAY_EXT_CODE) + header)
            parts.append(array.reshape(-1).view(np.uint8).data)
            large = True
        else:
            parts.append(_encoder.encode(value))
    parts.append(plan.suffix)
    return parts, large


def encode_reusing(message: Any, buffer: bytearray) -> bytes | bytearray:
    """Like :func:`encode_payload`, but a message with a large array is written into ``buffer``.

    For a publisher that sends big frames one after another: the buffer is resized to the payload's
    length only when that changes, so no 3.7 MB allocation is made per frame. A fresh allocation of
    that size costs ~900 page faults whenever glibc has handed the previous one back to the kernel,
    which measured 2 ms per frame, five times the copy itself. The caller must not reuse the buffer
    before the payload has been handed over (zenoh copies it when put() is called).
    """
    plan = _LARGE_PLANS.get(type(message))
    if plan is None:
        return encode_payload(message)
    parts, large = _large_parts(message, plan)
    if not large:
        return b"".join(parts)
    total = sum(len(part) for part in parts)
    if len(buffer) != total:
        if len(buffer) > total:
            del buffer[total:]
        else:
            buffer.extend(bytes(total - len(buffer)))
    view = memoryview(buffer)
    at = 0
    for part in parts:
        view[at : at + len(part)] = part
        at += len(part)
    view.release()
    return buffer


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


def encoding_of(message_type: type[Message]) -> str:
    """The zenoh encoding string that names a message type: ``application/msgpack;Schema@version``."""
    return f"{ENCODING_PREFIX}{message_type.SCHEMA}@{message_type.VERSION}"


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
        decoder = _DECODERS[message_type] = msgspec.msgpack.Decoder(
            message_type, ext_hook=_ext_to_array, dec_hook=_dec_hook
        )
    return decoder


def decode(payload: bytes | bytearray | memoryview, message_type: type[M]) -> M:
    """Decode and validate a payload as ``message_type``; raise :class:`DecodeError` on any fault."""
    try:
        header = _header_decoder.decode(payload)
    except (msgspec.DecodeError, msgspec.ValidationError) as error:
        raise DecodeError(f"not a graspling message: {error}") from None
    if header._schema != message_type.SCHEMA or header._v != message_type.VERSION:
        raise DecodeError(
            f"expected schema {message_type.SCHEMA}@{message_type.VERSION}, got {header._schema or '?'}@{header._v}",
            "_schema",
        )
    decoder = _DECODERS.get(message_type) or _decoder_for(message_type)
    try:
        message: M = decoder.decode(payload)
    except msgspec.ValidationError as error:
        text = str(error)
        field = text.rsplit("at `", 1)[1].rstrip("`") if "at `" in text else None
        raise DecodeError(text.split(" - at ")[0], field) from None
    except msgspec.DecodeError as error:
        raise DecodeError(f"malformed msgpack: {error}") from None
    checks = _CHECKS.get(message_type)
    if checks is None or checks:  # most small messages have nothing msgspec did not check already
        validate(message)
    return message


def validate(message: Any, path: str = "$") -> None:
    """Check array specs and finiteness of a (decoded or freshly built) message; raise DecodeError."""
    for name, spec, kind in _field_checks(type(message)):
        value = getattr(message, name)
        if value is None:
            continue
        if spec is not None:
            if type(value) is not np.ndarray and not isinstance(value, np.ndarray):
                raise DecodeError(f"expected an array, got {type(value).__name__}", f"{path}.{name}")
            spec.check(value, f"{path}.{name}")
        elif kind == "float":
            if not math.isfinite(value):
                raise DecodeError("NaN or infinity where a number is required", f"{path}.{name}")
        elif kind == "floats":
            for index, item in enumerate(value):
                if not math.isfinite(item):
                    raise DecodeError("NaN or infinity where a number is required", f"{path}.{name}[{index}]")
        elif kind == "float_map":
            for key, item in value.items():
                if not math.isfinite(item):
                    raise DecodeError("NaN or infinity where a number is required", f"{path}.{name}.{key}")
        elif kind == "message":
            validate(value, f"{path}.{name}")
        elif kind == "messages":
            for index, item in enumerate(value):
                validate(item, f"{path}.{name}[{index}]")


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
