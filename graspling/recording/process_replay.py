"""Process replay: recorded Kinect frames run through the featurizer, the 127 features held to references.

    python -m graspling.recording.check tests/data/featurizer-replay.mcap            # the check, a table
    python -m graspling.recording.check tests/data/featurizer-replay.mcap --update   # after an intended change

From Python, without a bus::

    from graspling.recording.process_replay import compare, featurizer_config, load_references, replay

    results = replay(frames, transform, featurizer_config())  # PointCloudFrame list, the tf/kinect/robot answer
    comparison = compare(results, load_references("tests/data/featurizer-replay.references.json"))
    comparison.ok, [(move.feature, move.largest_change) for move in comparison.moved]

The frames go through the featurizer service's own code path: its :class:`Config` (the settings the
thesis experiment starts it with: its defaults and the experiment's ``bbox_kind``), ``build_manager`` and
``PerceptionManager.features_of``, the same calls ``featurizer/features`` makes for a fetched frame; only
the frame-age check is off (a recorded frame is old by the time it is replayed). Measured: with
``graspling up --only icub-sim,kinect-sim,featurizer``, the ``featurizer/features`` answers for the four
test objects at both stage-1 positions equal, bit for bit, the replay of the ``kinect/points`` frames
they were computed from (tests/recording/test_process_replay.py checks two of them).

The tolerance, and how it was chosen. A feature moved on a frame when
``|value - reference| > abs + rel * |reference|`` with the pair of its group (:data:`TOLERANCE`;
:func:`feature_group`: the box's size, centre and yaw, and per histogram family its 20 fractions, its
extremes min/max and its moments mean/std). Measured on the 8 frames of tests/data/featurizer-replay.mcap
(``python -m graspling.recording.process_replay`` repeats the measurement, about 30 s):

* the same frames twice, and with BLAS held to 1 and to 2 threads (``threadpoolctl``): bit-identical,
  every one of the 127 features on every frame;
* a stand-in for another machine's arithmetic (other BLAS kernels, another numpy's SIMD summation
  order): every coordinate of every frame moved one float32 ulp up or down at random, four draws. The
  largest changes: 1.8e-7 m on the box, 3e-6 rad on the yaw, 1.4e-5 rad on the angles' extremes and
  3.9e-7 on their moments, 6.6e-5 on the shape index's extremes, 0.019 1/m on k1's extremes (its
  min of -80 1/m, an ill-conditioned single sample) and 3.5e-4 1/m on its moments; no surface sample
  crossed a histogram bin edge. Each is at most 0.025 of its group's tolerance (40x headroom or more);
* what real changes move, in tolerances: the zenith measured 0.1 deg off moves the zenith's histogram
  43x, its moments 17x, its extremes 1.7x, and nothing else; the flat-point threshold 8 -> 8.5 1/m
  moves the shape index's histogram 21x and moments 41x; another RANSAC seed (the same table, a plane
  a fraction of a millimetre off) moves the box 40x and most histograms 5-18x.

Histogram fractions are multiples of 1/N, N the object's surface samples (544-1,161 on these frames):
their tolerance, 5e-4, is below one sample, so a single sample that changes bin is reported. No noise
above moved one; if another machine's arithmetic ever does, the check names that bin with a change of
exactly 1/N, which tells it from a change of the computation (that moves many).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, get_args

import numpy as np

from graspling.services.featurizer.errors import FeaturizerError
from graspling.services.featurizer.service import Config, build_manager
from graspling.shared import messages as m
from graspling.shared.feature_schema import FEATURE_NAMES, FEATURE_SET
from graspling.shared.messages.features import BoxKind

FAMILIES = ("azimuth", "zenith", "shape_index", "k1", "k2")


def feature_group(name: str) -> str:
    """The group a feature's tolerance is stated for: ``bbox_size``, ``bbox_center``, ``bbox_yaw``, and per
    histogram family its 20 fractions ``<family>_hist``, its ``<family>_extremes`` (min, max: one sample
    each, the least well-conditioned numbers) and ``<family>_moments`` (mean, std: averages over all)."""
    for prefix in ("bbox_size", "bbox_center", "bbox_yaw"):
        if name.startswith(prefix):
            return prefix
    for family in FAMILIES:
        if name.startswith(family + "_"):
            statistic = name[len(family) + 1 :]
            if statistic.startswith("hist_"):
                return f"{family}_hist"
            return f"{family}_extremes" if statistic in ("min", "max") else f"{family}_moments"
    raise KeyError(f"feature {name!r} belongs to no group")


GROUPS: dict[str, tuple[int, ...]] = {}
for _index, _name in enumerate(FEATURE_NAMES):
    GROUPS.setdefault(feature_group(_name), ())
    GROUPS[feature_group(_name)] += (_index,)


@dataclass(frozen=True)
class Tolerance:
    """A feature moved when ``|value - reference| > abs + rel * |reference|``."""

    abs: float
    rel: float = 0.0

    def allows(self, reference: float) -> float:
        """The largest change allowed from ``reference``."""
        return self.abs + self.rel * abs(reference)


# The tolerance per group, chosen from the measurement in the module docstring.
TOLERANCE: dict[str, Tolerance] = {
    "bbox_size": Tolerance(1e-5),  # m
    "bbox_center": Tolerance(1e-5),  # m
    "bbox_yaw": Tolerance(2e-4),  # rad
    **{f"{family}_hist": Tolerance(5e-4) for family in FAMILIES},  # fractions: below one sample (1/N, N <= 1,500)
    "azimuth_extremes": Tolerance(1e-3),  # rad
    "azimuth_moments": Tolerance(1e-4),  # rad
    "zenith_extremes": Tolerance(1e-3),  # rad
    "zenith_moments": Tolerance(1e-4),  # rad
    "shape_index_extremes": Tolerance(5e-3),  # unitless, in [-1, 1]
    "shape_index_moments": Tolerance(1e-4),
    "k1_extremes": Tolerance(0.05, 0.01),  # 1/m, up to ~100
    "k1_moments": Tolerance(0.02),  # 1/m
    "k2_extremes": Tolerance(0.05, 0.01),  # 1/m
    "k2_moments": Tolerance(0.02),  # 1/m
}


class ReferenceError(ValueError):
    """References that cannot be read or do not belong to the recording or the featurizer."""


@dataclass(frozen=True)
class FrameResult:
    """What the featurizer made of one recorded frame: its features, or the error it answered."""

    seq: int
    scene_seq: int
    values: np.ndarray | None  # (127,) float64 in FEATURE_NAMES' order; None when the featurizer failed
    bbox_center: tuple[float, float, float] | None = None  # m, robot frame
    bbox_size: tuple[float, float, float] | None = None  # m
    bbox_yaw: float | None = None  # rad
    error: str | None = None  # "code: message" of the FeaturizerError


def featurizer_config(bbox_kind: BoxKind | None = None) -> Config:
    """The featurizer service's config as the thesis experiment starts it (its defaults and the thesis
    config's ``bbox_kind``, or ``bbox_kind``), frames of any age accepted."""
    if bbox_kind is None:
        from graspling.services.coordinator.experiment.plan import preset

        bbox_kind = preset("thesis").bbox_kind
    config = Config()
    features = dataclasses.replace(config.features, bbox_kind=bbox_kind)
    return dataclasses.replace(config, features=features, max_frame_age_s=0.0)


def replay(
    frames: Iterable[m.PointCloudFrame], transform: m.Transform, config: Config | None = None
) -> list[FrameResult]:
    """Each frame through the featurizer as ``featurizer/features`` runs it, with the recorded calibration."""
    manager = build_manager(config or featurizer_config())
    results = []
    for frame in frames:
        try:
            reply = manager.features_of(frame, transform)
        except FeaturizerError as error:
            results.append(FrameResult(frame.seq, frame.scene_seq, None, error=f"{error.code}: {error.message}"))
            continue
        results.append(
            FrameResult(
                seq=frame.seq,
                scene_seq=frame.scene_seq,
                values=np.asarray(reply.values, dtype=np.float64),
                bbox_center=_triple(reply.bbox_center),
                bbox_size=_triple(reply.bbox_size),
                bbox_yaw=float(reply.bbox_yaw),
            )
        )
    return results


def _triple(values: np.ndarray) -> tuple[float, float, float]:
    return (float(values[0]), float(values[1]), float(values[2]))


# ------------------------------------------------------------------------------------------ references


@dataclass(frozen=True)
class References:
    """The stored features of a recording's frames and the tolerance they are held to."""

    feature_set: str
    bbox_kind: BoxKind
    tolerance: dict[str, Tolerance]
    frames: dict[int, tuple[int, np.ndarray | None, str | None]]  # seq -> (scene_seq, values, error code)


def references_of(
    results: Sequence[FrameResult], config: Config, tolerance: dict[str, Tolerance] | None = None
) -> dict[str, Any]:
    """The references JSON document for ``results`` (``--update`` writes it)."""
    tolerance = TOLERANCE if tolerance is None else tolerance
    frames: list[dict[str, Any]] = []
    for result in results:
        entry: dict[str, Any] = {"seq": result.seq, "scene_seq": result.scene_seq}
        if result.values is None:
            entry["values"] = None
            entry["error"] = result.error
        else:
            entry["values"] = [float(value) for value in result.values]  # repr round-trips float64 exactly
        frames.append(entry)
    return {
        "feature_set": FEATURE_SET,
        "bbox_kind": config.features.bbox_kind,
        "tolerance": {group: {"abs": t.abs, "rel": t.rel} for group, t in tolerance.items()},
        "frames": frames,
    }


def write_references(path: str | Path, document: dict[str, Any]) -> None:
    """Write a references document, one tolerance group and one frame per line (an update's diff reads)."""
    lines = ["{"]
    lines += [f"  {json.dumps(key)}: {json.dumps(document[key])}," for key in document if key not in SECTIONS]
    lines.append('  "tolerance": {')
    groups = list(document["tolerance"].items())
    lines += [
        f"    {json.dumps(g)}: {json.dumps(pair)}" + ("," if i < len(groups) - 1 else "")
        for i, (g, pair) in enumerate(groups)
    ]
    lines.append("  },")
    lines.append('  "frames": [')
    frames = document["frames"]
    lines += ["    " + json.dumps(frame) + ("," if i < len(frames) - 1 else "") for i, frame in enumerate(frames)]
    lines += ["  ]", "}"]
    Path(path).write_text("\n".join(lines) + "\n")


SECTIONS = ("tolerance", "frames")


def load_references(path: str | Path) -> References:
    """Read a references file; :class:`ReferenceError` (one line) for a missing or malformed one."""
    try:
        document = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ReferenceError(f"{path}: no such references file (--update writes it)") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ReferenceError(f"{path}: not a references file: {error}") from None
    try:
        tolerance = {
            group: Tolerance(float(pair["abs"]), float(pair.get("rel", 0.0)))
            for group, pair in document["tolerance"].items()
        }
        frames: dict[int, tuple[int, np.ndarray | None, str | None]] = {}
        for frame in document["frames"]:
            values = frame["values"]
            array = None if values is None else np.asarray(values, dtype=np.float64)
            if array is not None and array.shape != (len(FEATURE_NAMES),):
                raise ValueError(f"frame {frame['seq']} has {array.size} values, not {len(FEATURE_NAMES)}")
            frames[int(frame["seq"])] = (int(frame["scene_seq"]), array, frame.get("error"))
        bbox_kind = document["bbox_kind"]
        if bbox_kind not in get_args(BoxKind):
            raise ValueError(f"bbox_kind {bbox_kind!r} is none of {', '.join(get_args(BoxKind))}")
        references = References(str(document["feature_set"]), bbox_kind, tolerance, frames)
    except (KeyError, TypeError, ValueError, AttributeError) as error:
        raise ReferenceError(f"{path}: malformed references: {type(error).__name__}: {error}") from None
    missing = sorted(set(GROUPS) - set(tolerance))
    if missing:
        raise ReferenceError(f"{path}: no tolerance for the groups {', '.join(missing)}")
    return references


# ------------------------------------------------------------------------------------------ comparison


@dataclass(frozen=True)
class FrameChange:
    """One feature on one frame beyond its tolerance."""

    seq: int
    reference: float
    value: float

    @property
    def change(self) -> float:
        return self.value - self.reference


@dataclass(frozen=True)
class FeatureMove:
    """A feature that moved beyond its tolerance on some frames."""

    feature: str
    group: str
    tolerance: Tolerance
    frames: tuple[FrameChange, ...]

    @property
    def largest_change(self) -> float:
        """The change of largest magnitude, signed (value minus reference)."""
        return max((frame.change for frame in self.frames), key=abs)

    def as_dict(self) -> dict[str, Any]:
        return {
            "feature": self.feature,
            "group": self.group,
            "frames_moved": len(self.frames),
            "largest_change": self.largest_change,
            "tolerance": {"abs": self.tolerance.abs, "rel": self.tolerance.rel},
            "frames": [{"seq": f.seq, "reference": f.reference, "value": f.value} for f in self.frames],
        }


@dataclass(frozen=True)
class Comparison:
    """Which features moved on which frames, and which frames changed outcome (features <-> error)."""

    frames: int
    moved: tuple[FeatureMove, ...] = ()
    outcome_changed: tuple[dict[str, Any], ...] = field(default=())

    @property
    def ok(self) -> bool:
        return not self.moved and not self.outcome_changed

    def as_dict(self) -> dict[str, Any]:
        return {
            "ok": self.ok,
            "frames": self.frames,
            "moved": [move.as_dict() for move in self.moved],
            "outcome_changed": list(self.outcome_changed),
        }


def check_matches(results: Sequence[FrameResult], references: References, bbox_kind: str) -> None:
    """ReferenceError when the references are of another feature set, box or recording."""
    if references.feature_set != FEATURE_SET:
        raise ReferenceError(
            f"the references are of feature set {references.feature_set}, the featurizer computes {FEATURE_SET}"
        )
    if references.bbox_kind != bbox_kind:
        raise ReferenceError(f"the references are of the {references.bbox_kind!r} box, not {bbox_kind!r}")
    recorded = {result.seq for result in results}
    if recorded != set(references.frames):
        raise ReferenceError(
            f"the references hold frames {sorted(references.frames)}, the recording {sorted(recorded)}: "
            "references of another recording"
        )


def compare(results: Sequence[FrameResult], references: References) -> Comparison:
    """Each result against its reference frame (by ``seq``): the features beyond their group's tolerance."""
    changes: dict[int, list[FrameChange]] = {}
    outcome: list[dict[str, Any]] = []
    for result in results:
        _, expected, expected_error = references.frames[result.seq]
        if expected is None or result.values is None:
            if (expected is None) != (result.values is None):
                outcome.append(
                    {"seq": result.seq, "reference": expected_error or "features", "now": result.error or "features"}
                )
            continue
        for group, indices in GROUPS.items():
            tolerance = references.tolerance[group]
            for index in indices:
                reference, value = float(expected[index]), float(result.values[index])
                if not abs(value - reference) <= tolerance.allows(reference) or math.isnan(value):
                    changes.setdefault(index, []).append(FrameChange(result.seq, reference, value))
    moved = tuple(
        FeatureMove(
            FEATURE_NAMES[index],
            feature_group(FEATURE_NAMES[index]),
            references.tolerance[feature_group(FEATURE_NAMES[index])],
            tuple(frames),
        )
        for index, frames in sorted(changes.items())
    )
    return Comparison(frames=len(results), moved=moved, outcome_changed=tuple(outcome))


# ------------------------------------------------------------------------------------------ measurement


def largest_differences(
    first: Sequence[FrameResult], second: Sequence[FrameResult], in_tolerances: bool = False
) -> dict[str, float]:
    """Per group, the largest |difference| of a feature between two replays of the same frames; with
    ``in_tolerances`` in units of the tolerance at the first replay's value (1 = at the limit)."""
    out = dict.fromkeys(GROUPS, 0.0)
    for a, b in zip(first, second, strict=True):
        if a.values is None or b.values is None:
            continue
        difference = np.abs(a.values - b.values)
        if in_tolerances:
            allowed = np.array(
                [
                    TOLERANCE[feature_group(name)].allows(value)
                    for name, value in zip(FEATURE_NAMES, a.values, strict=True)
                ]
            )
            difference = difference / allowed
        for group, indices in GROUPS.items():
            out[group] = max(out[group], float(difference[list(indices)].max()))
    return out


def one_ulp_apart(frames: Sequence[m.PointCloudFrame], seed: int = 0) -> list[m.PointCloudFrame]:
    """The frames with every point's coordinates moved one float32 ulp up or down at random: a stand-in
    for another machine's arithmetic (other BLAS kernels, another summation order)."""
    rng = np.random.default_rng(seed)
    moved = []
    for frame in frames:
        towards = np.where(rng.random(frame.points.shape) < 0.5, -np.inf, np.inf).astype(np.float32)
        points = np.nextafter(frame.points, towards)
        moved.append(dataclasses.replace(frame, points=points))
    return moved


def measure_noise(
    frames: Sequence[m.PointCloudFrame], transform: m.Transform, ulp_seeds: int = 4
) -> dict[str, dict[str, float]]:
    """The measurement the tolerance was chosen from: per group, the largest change between two replays,
    between BLAS held to 1 and to 2 threads, and between the frames and their one-ulp neighbours (the
    largest over ``ulp_seeds`` draws of the directions), that last also in units of the tolerance."""
    from threadpoolctl import threadpool_limits

    config = featurizer_config()
    with threadpool_limits(limits=1):
        base = replay(frames, transform, config)
        again = replay(frames, transform, config)
    with threadpool_limits(limits=2):
        two_threads = replay(frames, transform, config)
    one_ulp = dict.fromkeys(GROUPS, 0.0)
    one_ulp_ratio = dict.fromkeys(GROUPS, 0.0)
    for seed in range(ulp_seeds):
        nudged = replay(one_ulp_apart(frames, seed), transform, config)
        for out, ratio in ((one_ulp, False), (one_ulp_ratio, True)):
            moved = largest_differences(base, nudged, in_tolerances=ratio)
            out.update({group: max(out[group], moved[group]) for group in GROUPS})
    return {
        "repeat": largest_differences(base, again),
        "blas_threads_1_vs_2": largest_differences(base, two_threads),
        "one_ulp": one_ulp,
        "one_ulp_in_tolerances": one_ulp_ratio,
    }


def main(argv: list[str] | None = None) -> int:
    """Print :func:`measure_noise` for a recording (default: the test recording) as a table."""
    import argparse

    from graspling.recording.check import read_featurizer_input

    parser = argparse.ArgumentParser(prog="python -m graspling.recording.process_replay", description=__doc__)
    parser.add_argument("file", nargs="?", default="tests/data/featurizer-replay.mcap", help="an MCAP recording")
    parser.add_argument("--json", action="store_true", help="the measurement as JSON")
    args = parser.parse_args(argv)
    recorded = read_featurizer_input(args.file)
    measured = measure_noise(list(recorded.frames()), recorded.transform)
    if args.json:
        print(json.dumps(measured))
        return 0
    columns = list(measured)
    print(f"{'group':<18}" + "".join(f"{column:>22}" for column in columns))
    for group in GROUPS:
        print(f"{group:<18}" + "".join(f"{measured[column][group]:>22.3g}" for column in columns))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
