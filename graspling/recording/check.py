"""``graspling replay --check FILE --service featurizer``: a recording's frames through today's featurizer.

    python -m graspling.recording.check tests/data/featurizer-replay.mcap
    python -m graspling.recording.check --check tests/data/featurizer-replay.mcap --service featurizer --json
    python -m graspling.recording.check tests/data/featurizer-replay.mcap --update   # after an intended change

Reads the recorded ``kinect/points`` frames and the ``tf/kinect/robot`` answer of an MCAP recording
(the layout of :mod:`graspling.recording.mcap_format`), runs them through the featurizer as
``featurizer/features`` would (:mod:`.process_replay`), and compares the 127 features of every frame
with the references (default: ``NAME.references.json`` next to ``NAME.mcap``). It prints a table of the
features that moved beyond their tolerance: the feature, on how many frames, the largest change and
the tolerance. ``--update`` writes the references from this run instead (docs/record-replay.md,
"Process replay").

Exit codes: 0 nothing moved (or the references were written); 1 some feature moved, or a frame the
featurizer answered before now fails (or the other way round); 2 bad input: a missing, truncated or
foreign file, a recording without frames or calibration, missing or malformed references, references
of another recording or feature set, bad arguments. Errors are one line on stderr; with ``--json``
stdout carries JSON alone (``{"error": ...}`` on failure).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcap.reader import make_reader

from graspling.json_stdout import json_alone_on_stdout
from graspling.recording.process_replay import (
    Comparison,
    ReferenceError,
    check_matches,
    compare,
    featurizer_config,
    load_references,
    references_of,
    replay,
    write_references,
)
from graspling.shared import codec, keys
from graspling.shared import messages as m
from graspling.shared.errors import error_document

EXIT_OK, EXIT_MOVED, EXIT_BAD_INPUT = 0, 1, 2
SERVICES = ("featurizer",)  # the services a process replay can check


class RecordingError(ValueError):
    """A file that is not a graspling recording with what a featurizer check needs."""


@dataclass(frozen=True)
class FeaturizerInput:
    """What a featurizer check reads from a recording: the calibration at once, the frames one by one
    (a 10 s recording holds 300 frames of 3.7 MB; they are decoded as they are featurized)."""

    path: Path
    namespace: str
    transform: m.Transform
    frame_count: int

    def frames(self) -> Iterator[m.PointCloudFrame]:
        """The recorded ``kinect/points`` frames in log-time order; RecordingError for a damaged one."""
        for payload in _payloads(self.path, keys.KINECT_POINTS.path):
            try:
                yield codec.decode(payload, m.PointCloudFrame)
            except codec.DecodeError as error:
                raise RecordingError(f"{self.path}: a recorded kinect/points frame does not decode: {error}") from None


def read_featurizer_input(path: str | Path) -> FeaturizerInput:
    """A recording's ``tf/kinect/robot`` reply and its ``kinect/points`` frames, read with the plain
    ``mcap`` reader; :class:`RecordingError` (one line) for anything that is not such a recording."""
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"{path}: no such file")
    points_path, tf_path = keys.KINECT_POINTS.path, keys.KINECT_TF.path
    with _reading(path):
        with path.open("rb") as stream:
            reader = make_reader(stream)
            header = reader.get_header()
            if header.profile != "graspling":
                raise RecordingError(f"{path}: an MCAP file of profile {header.profile!r}, not a graspling recording")
            metadata = {record.name: dict(record.metadata) for record in reader.iter_metadata()}
            summary = reader.get_summary()
        counts: dict[str, int] = {}
        if summary is not None:
            for channel in summary.channels.values():
                if channel.topic in (points_path, tf_path):
                    _check_channel(path, channel.topic, channel.message_encoding, dict(channel.metadata))
                    if summary.statistics is not None:
                        count = summary.statistics.channel_message_counts.get(channel.id, 0)
                        counts[channel.topic] = counts.get(channel.topic, 0) + count
        if summary is None or summary.statistics is None:  # a writer without statistics: count them
            counts[points_path] = sum(1 for _ in _payloads(path, points_path))
        replies = list(_payloads(path, tf_path))
    namespace = metadata.get("graspling", {}).get("namespace", keys.DEFAULT_NAMESPACE)
    if not counts.get(points_path):
        raise RecordingError(f"{path}: no {points_path} frames recorded")
    if not replies:
        raise RecordingError(f"{path}: no {tf_path} answer recorded (the calibration the featurizer needs)")
    try:
        transform = codec.decode(replies[-1], m.Transform)
    except codec.DecodeError as error:
        raise RecordingError(f"{path}: the recorded {tf_path} answer does not decode: {error}") from None
    return FeaturizerInput(path, namespace, transform, counts[points_path])


@contextlib.contextmanager
def _reading(path: Path) -> Iterator[None]:
    """The mcap library's and zstd's many errors for a damaged file as one RecordingError."""
    try:
        yield
    except RecordingError:
        raise
    except Exception as error:
        raise RecordingError(
            f"{path}: not a readable MCAP recording, truncated or damaged ({type(error).__name__}: {error})"
        ) from None


def _payloads(path: Path, topic: str) -> Iterator[bytes]:
    """The data of every message on ``topic``, in log-time order."""
    with _reading(path), path.open("rb") as stream:
        for _schema, channel, message in make_reader(stream).iter_messages(topics=[topic]):
            _check_channel(path, channel.topic, channel.message_encoding, dict(channel.metadata))
            yield bytes(message.data)


def _check_channel(path: Path, topic: str, encoding: str, metadata: dict[str, str]) -> None:
    key = keys.by_path(topic)
    expected = key.message if key.kind is keys.Kind.PUB else key.reply
    assert expected is not None
    kind = "publication" if key.kind is keys.Kind.PUB else "rpc-reply"
    found = (encoding, metadata.get("kind"), metadata.get("schema"), metadata.get("schema_version"))
    wanted = ("graspling-msgpack", kind, expected.SCHEMA, str(expected.VERSION))
    if found != wanted:
        raise RecordingError(f"{path}: channel {topic} holds {found}, expected {wanted}")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="graspling replay --check",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        exit_on_error=False,
    )
    parser.add_argument("file", nargs="?", type=Path, help="the MCAP recording (or --check FILE)")
    parser.add_argument("--check", dest="check_file", type=Path, metavar="FILE", help="the MCAP recording")
    parser.add_argument("--service", default="featurizer", help="the service to check: featurizer")
    parser.add_argument("--references", type=Path, help="references JSON (default: NAME.references.json)")
    parser.add_argument("--update", action="store_true", help="write the references from this run")
    parser.add_argument("--json", action="store_true", help="JSON alone on stdout")
    return parser


def default_references(recording: Path) -> Path:
    """``NAME.references.json`` next to ``NAME.mcap``."""
    return recording.with_name(recording.name.removesuffix(".mcap") + ".references.json")


def run(args: argparse.Namespace) -> tuple[int, dict[str, Any], str]:
    """The check (or the update): the exit code, the JSON-able result and the text to print; raises
    RecordingError, ReferenceError for bad input."""
    recording = args.check_file or args.file
    if recording is None:
        raise RecordingError("no recording given: graspling replay --check FILE --service featurizer")
    if args.service not in SERVICES:
        raise RecordingError(f"cannot check service {args.service!r}; process replay checks: {', '.join(SERVICES)}")
    references_file = args.references or default_references(recording)
    recorded = read_featurizer_input(recording)
    if args.update:
        config = featurizer_config()
        results = replay(recorded.frames(), recorded.transform, config)
        write_references(references_file, references_of(results, config))
        failed = [result.seq for result in results if result.values is None]
        text = f"wrote {references_file}: references of {len(results)} frames"
        text += f"; the featurizer failed on frames {failed}" if failed else ""
        return EXIT_OK, {"updated": str(references_file), "frames": len(results), "failed_frames": failed}, text
    references = load_references(references_file)
    config = featurizer_config(references.bbox_kind)
    results = replay(recorded.frames(), recorded.transform, config)
    check_matches(results, references, config.features.bbox_kind)
    comparison = compare(results, references)
    result = {"file": str(recording), "references": str(references_file), **comparison.as_dict()}
    return (EXIT_OK if comparison.ok else EXIT_MOVED), result, table(comparison)


def table(comparison: Comparison) -> str:
    """The features that moved, the largest change (in tolerances) first."""
    if comparison.ok:
        return f"all 127 features of {comparison.frames} frames within tolerance"
    lines = []
    if comparison.moved:
        width = max(len("feature"), *(len(move.feature) for move in comparison.moved))
        lines.append(f"{'feature':<{width}}  frames moved  largest change  tolerance")
        for move in sorted(
            comparison.moved, key=lambda move: abs(move.largest_change) / move.tolerance.abs, reverse=True
        ):
            tolerance = f"{move.tolerance.abs:g}" + (f" + {move.tolerance.rel:g}|ref|" if move.tolerance.rel else "")
            moved = f"{len(move.frames)}/{comparison.frames}"
            lines.append(f"{move.feature:<{width}}  {moved:>12}  {move.largest_change:>+14.6g}  {tolerance}")
        groups = ", ".join(dict.fromkeys(move.group for move in comparison.moved))
        lines.append(f"{len(comparison.moved)} of 127 features moved, in the groups {groups}")
    for change in comparison.outcome_changed:
        lines.append(f"frame {change['seq']}: was {change['reference']}, now {change['now']}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """``graspling replay --check FILE --service featurizer [--references REF] [--update] [--json]``."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if "--json" not in argv:
        return _main(argv, as_json=False)
    with json_alone_on_stdout():
        return _main(argv, as_json=True)


def _main(argv: list[str], as_json: bool) -> int:
    try:
        args = build_parser().parse_args(argv)
        code, result, text = run(args)
    except SystemExit as exit:  # --help (0), or an unknown flag: argparse printed its usage line already
        if exit.code and as_json:
            print(json.dumps(error_document("usage", "graspling replay --check: bad arguments (see --help)")))
        return EXIT_BAD_INPUT if exit.code else EXIT_OK
    except (argparse.ArgumentError, RecordingError, ReferenceError) as error:
        message = f"graspling replay --check: {error}"
        print(message, file=sys.stderr)
        if as_json:
            print(json.dumps(error_document("bad_input", message)))
        return EXIT_BAD_INPUT
    print(json.dumps(result) if as_json else text)
    return code


if __name__ == "__main__":
    raise SystemExit(main())
