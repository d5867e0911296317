"""graspling's MCAP recordings: the layout, a writer and a reader.

    graspling record kinect/points icub/right_arm/state --out r.mcap --seconds 10
    python -c "from graspling.recording.mcap_format import open_recording; print(open_recording('r.mcap').info)"

A recording is a plain MCAP file (https://mcap.dev): ``mcap info r.mcap`` and ``mcap.reader.make_reader``
open it, and Foxglove shows its mirrors. The layout, which every reader and writer of graspling keeps:

File
    header profile ``"graspling"``, library ``"graspling <version>"``; one metadata record named
    ``"graspling"`` with ``namespace`` (the recorded namespace), ``contract_version``
    (``keys.CONTRACT_VERSION``), ``graspling_version`` and ``recorded_keys`` (the key paths asked for,
    comma-separated). Chunks are compressed with zstd.

Publications — one channel per recorded publication key
    topic = the key's path relative to the namespace (``kinect/points``); message encoding
    ``"graspling-msgpack"``; channel metadata ``{"kind": "publication", "schema": SCHEMA,
    "schema_version": str(VERSION)}``. The channel's schema is named after the message's SCHEMA, with
    encoding ``"graspling-msgpack"`` and as data the UTF-8 JSON ``{"schema", "version", "fields": [the
    field names]}``. Each message's data is the exact payload the bus carried (the codec's msgpack map,
    docs/wire-format.md); its log_time and publish_time are the publisher's stamp in ns (the message's
    ``stamp`` field where it has one, else the time it was received); its sequence counts the
    channel's messages from 0.

rpc replies — one channel per recorded rpc answer (``tf/kinect/robot``, ``world/objects`` …)
    topic = the key's path; channel metadata ``{"kind": "rpc-reply", "schema": the reply's SCHEMA,
    "schema_version": …, "request": the request's bytes in hex}`` (usually the empty request); the
    schema as for publications, of the reply type; data = the reply's payload bytes.

Foxglove mirrors — optional extras that a replay ignores
    topics prefixed ``"foxglove/"`` (``foxglove/kinect/points`` as ``foxglove.PointCloud``,
    ``foxglove/kinect/depth`` as ``foxglove.RawImage``, ``foxglove/icub/joints`` as
    ``foxglove.JointStates``), message encoding ``"protobuf"``, the schema from the Foxglove SDK's
    ``get_schema()``; channel metadata ``{"kind": "foxglove"}``.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import IO, Any, NamedTuple

import mcap.writer
import zstandard
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

import graspling
from graspling.shared import keys
from graspling.shared.keys import AnyKey, Kind

PROFILE = "graspling"
LIBRARY = f"graspling {graspling.__version__}"
METADATA_NAME = "graspling"
MESSAGE_ENCODING = "graspling-msgpack"
SCHEMA_ENCODING = "graspling-msgpack"
KIND_PUBLICATION = "publication"
KIND_RPC_REPLY = "rpc-reply"
KIND_FOXGLOVE = "foxglove"
FOXGLOVE_PREFIX = "foxglove/"
FOXGLOVE_ENCODING = "protobuf"

# mcap's writer compresses every chunk with zstandard.compress(), zstd's level 3: 35-60 ms for one
# 3.7 MB point cloud on this project's 2-core machine, more than a 30 Hz frame period. Level 1 takes
# 10-15 ms and compresses the clouds as well (measured 0.244 against 0.250 of the raw size), so the
# writer's module is handed a level-1 compressor.
ZSTD_LEVEL = 1
_LEVEL_1 = SimpleNamespace(compress=zstandard.ZstdCompressor(level=ZSTD_LEVEL).compress)
mcap.writer.zstandard = _LEVEL_1  # type: ignore[assignment,attr-defined]


class RecordingError(ValueError):
    """A file that is not a readable graspling recording (missing, truncated, another profile)."""


def schema_data(message_type: Any) -> bytes:
    """The schema record's data for a message type: UTF-8 JSON of its name, version and field names."""
    fields = [field.name for field in dataclasses.fields(message_type)]
    return json.dumps({"schema": message_type.SCHEMA, "version": message_type.VERSION, "fields": fields}).encode()


class RecordingWriter:
    """Writes one recording; call from one thread only (the recorder's writer thread).

    ``with RecordingWriter(path, namespace, recorded_keys) as out: out.add_publication(key, payload, t)``
    """

    def __init__(self, output: str | Path | IO[bytes], namespace: str, recorded_keys: list[str]) -> None:
        self._file: IO[bytes] | None = None
        stream: IO[bytes]
        if isinstance(output, str | Path):
            stream = self._file = open(output, "wb")  # noqa: SIM115 (closed in finish)
        else:
            stream = output
        # no chunk CRCs: 2 ms per 3.7 MB cloud, a fifth of the writer's time; a truncated file is still
        # told by its missing summary, and zstd frames carry their own checks
        self._writer = Writer(stream, compression=CompressionType.ZSTD, enable_crcs=False)
        self._writer.start(profile=PROFILE, library=LIBRARY)
        self._writer.add_metadata(
            METADATA_NAME,
            {
                "namespace": namespace,
                "contract_version": str(keys.CONTRACT_VERSION),
                "graspling_version": graspling.__version__,
                "recorded_keys": ",".join(recorded_keys),
            },
        )
        self._schemas: dict[tuple[str, str], int] = {}
        self._channels: dict[str, int] = {}
        self._sequences: dict[int, int] = {}
        self.messages = 0
        self.bytes_in = 0  # payload bytes handed in (before compression)

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.finish()

    def _schema_id(self, name: str, encoding: str, data: bytes) -> int:
        found = self._schemas.get((name, encoding))
        if found is None:
            found = self._schemas[(name, encoding)] = self._writer.register_schema(name, encoding, data)
        return found

    def _channel(self, topic: str, message_type: Any, metadata: dict[str, str]) -> int:
        channel = self._channels.get(topic)
        if channel is None:
            schema = self._schema_id(message_type.SCHEMA, SCHEMA_ENCODING, schema_data(message_type))
            channel = self._channels[topic] = self._writer.register_channel(topic, MESSAGE_ENCODING, schema, metadata)
        return channel

    def _add(self, channel: int, data: bytes | bytearray | memoryview, log_time_ns: int) -> None:
        sequence = self._sequences.get(channel, 0)
        self._sequences[channel] = sequence + 1
        self._writer.add_message(channel, log_time_ns, bytes(data), log_time_ns, sequence)
        self.messages += 1
        self.bytes_in += len(data)

    def add_publication(self, key: AnyKey, payload: bytes, log_time_ns: int) -> None:
        """One sample of a publication key, its payload as the bus carried it."""
        assert key.kind is Kind.PUB and key.message is not None, f"{key.path} is not a publication"
        metadata = {"kind": KIND_PUBLICATION, "schema": key.message.SCHEMA, "schema_version": str(key.message.VERSION)}
        self._add(self._channel(key.path, key.message, metadata), payload, log_time_ns)

    def add_rpc_reply(self, key: AnyKey, request: bytes, reply: bytes, log_time_ns: int) -> None:
        """An rpc's answer to ``request`` (its bytes), for a replay to give again."""
        assert key.kind is Kind.RPC and key.reply is not None, f"{key.path} is not an rpc"
        metadata = {
            "kind": KIND_RPC_REPLY,
            "schema": key.reply.SCHEMA,
            "schema_version": str(key.reply.VERSION),
            "request": request.hex(),
        }
        self._add(self._channel(key.path, key.reply, metadata), reply, log_time_ns)

    def add_foxglove(self, topic: str, schema: Any, data: bytes, log_time_ns: int) -> None:
        """A Foxglove mirror message: ``topic`` without the prefix, ``schema`` from ``get_schema()``."""
        full_topic = FOXGLOVE_PREFIX + topic
        channel = self._channels.get(full_topic)
        if channel is None:
            schema_id = self._schema_id(schema.name, schema.encoding, bytes(schema.data))
            channel = self._channels[full_topic] = self._writer.register_channel(
                full_topic, FOXGLOVE_ENCODING, schema_id, {"kind": KIND_FOXGLOVE}
            )
        self._add(channel, data, log_time_ns)

    def finish(self) -> None:
        """Write the summary and close the file (idempotent)."""
        if self._writer is None:
            return
        writer, self._writer = self._writer, None  # type: ignore[assignment]
        writer.finish()  # type: ignore[no-untyped-call]
        if self._file is not None:
            self._file.close()


class RecordedMessage(NamedTuple):
    """One message of a recording, as :meth:`Recording.messages` yields it."""

    topic: str  # the key path relative to the namespace, or "foxglove/…" for a mirror
    kind: str  # KIND_PUBLICATION, KIND_RPC_REPLY or KIND_FOXGLOVE
    schema: str  # the graspling SCHEMA (the Foxglove schema name for a mirror)
    schema_version: str
    log_time_ns: int
    payload: bytes
    request: bytes  # rpc replies: the request they answer; b"" otherwise


@dataclass(frozen=True)
class RecordingInfo:
    """The file's metadata record and its channels."""

    namespace: str
    contract_version: str
    graspling_version: str
    recorded_keys: list[str]
    topics: dict[str, str]  # topic -> kind
    message_counts: dict[str, int]  # topic -> messages (from the summary)
    start_ns: int
    end_ns: int


class Recording:
    """A graspling recording opened for reading; RecordingError for anything else.

    ``for message in open_recording("r.mcap").messages(): ...``
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise RecordingError(f"{self.path}: no such file")
        if os.path.getsize(self.path) == 0:
            raise RecordingError(f"{self.path}: empty file, not an MCAP recording")
        try:
            with open(self.path, "rb") as stream:
                self.info = self._read_info(stream)
        except RecordingError:
            raise
        except (McapError, EOFError, ValueError, KeyError, OSError, AttributeError) as error:
            reason = f"{type(error).__name__}: {error}"
            raise RecordingError(f"{self.path}: not a readable MCAP recording ({reason})") from None

    def _read_info(self, stream: IO[bytes]) -> RecordingInfo:
        reader = make_reader(stream)
        header = reader.get_header()
        if header.profile != PROFILE:
            raise RecordingError(f"{self.path}: MCAP profile {header.profile!r}, not a graspling recording")
        summary = reader.get_summary()
        if summary is None:
            raise RecordingError(f"{self.path}: no summary (a truncated recording? it was not closed)")
        metadata = next((m.metadata for m in reader.iter_metadata() if m.name == METADATA_NAME), None)
        if metadata is None:
            raise RecordingError(f"{self.path}: no {METADATA_NAME!r} metadata record")
        counts = summary.statistics.channel_message_counts if summary.statistics else {}
        topics = {channel.topic: channel.metadata.get("kind", "") for channel in summary.channels.values()}
        by_topic = {channel.topic: counts.get(channel_id, 0) for channel_id, channel in summary.channels.items()}
        statistics = summary.statistics
        return RecordingInfo(
            namespace=metadata.get("namespace", keys.DEFAULT_NAMESPACE),
            contract_version=metadata.get("contract_version", "?"),
            graspling_version=metadata.get("graspling_version", "?"),
            recorded_keys=[path for path in metadata.get("recorded_keys", "").split(",") if path],
            topics=topics,
            message_counts=by_topic,
            start_ns=statistics.message_start_time if statistics else 0,
            end_ns=statistics.message_end_time if statistics else 0,
        )

    def messages(self, topics: list[str] | None = None, foxglove: bool = False) -> Iterator[RecordedMessage]:
        """The messages in log-time order (of ``topics`` only, when given; mirrors only if ``foxglove``)."""
        try:
            with open(self.path, "rb") as stream:
                reader = make_reader(stream)
                for schema, channel, message in reader.iter_messages(topics=topics, log_time_order=True):
                    kind = channel.metadata.get("kind", "")
                    if kind == KIND_FOXGLOVE and not foxglove:
                        continue
                    yield RecordedMessage(
                        topic=channel.topic,
                        kind=kind,
                        schema=channel.metadata.get("schema", schema.name if schema else ""),
                        schema_version=channel.metadata.get("schema_version", ""),
                        log_time_ns=message.log_time,
                        payload=message.data,
                        request=bytes.fromhex(channel.metadata.get("request", "")),
                    )
        except (McapError, EOFError, ValueError, OSError) as error:
            raise RecordingError(f"{self.path}: damaged recording ({type(error).__name__}: {error})") from None


def open_recording(path: str | Path) -> Recording:
    """Open a recording for reading; raises :class:`RecordingError` with a one-line reason."""
    return Recording(path)


def key_of(message: RecordedMessage) -> AnyKey:
    """The key-table entry of a recorded publication or rpc reply; KeyError for a topic not in the table."""
    return keys.by_path(message.topic)
