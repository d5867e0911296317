"""Grasp reliability at a good offset: per catalog object and grasp style, how often a trial succeeds.

A try places the object at a random pose of the experiment's workspace (x, y, yaw as the coordinator
draws them), uses another seed (other joint offsets, so the palm lands a little elsewhere), and jitters
the object's good offset uniformly by ``--jitter`` on each axis (the learner's prediction error). Success
= the tactile verdict says ``held`` *and* the object really rose at least ``--rose`` m. The table also
gives how often the tactile verdict agrees with the truth, and with ``--bad`` the success rate 3 cm away
from the good offset in each direction (too deep, too far, forward, back, too high / low), which should
be low: a bounded region, as in the thesis' Figure 1.1.

    python -m graspling.tools.reliability --tries 20            # every object, both styles
    python -m graspling.tools.reliability --objects soup_can --styles side --bad
    python -m graspling.tools.reliability --set controller.squeeze=0.5 --set world.solver_iterations=20
    python -m graspling.tools.reliability --set trial.reach_s=1.2     # another reach duration
    python -m graspling.tools.reliability --styles side --shove       # and how far each reach shoved

Runs in this process and at most one worker process (``--workers 1``; 0 = this process only).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from graspling.services.icub_sim.catalog import DEFAULT_CATALOG
from graspling.services.icub_sim.controller_config import ControllerConfig
from graspling.services.icub_sim.trial import Robots, TrialResult, run_trial
from graspling.services.icub_sim.world import WorldConfig
from graspling.shared import workspace
from graspling.shared.catalog import load_catalog
from graspling.shared.vocabulary import GRASP_STYLES

# The experiment's band of random poses: x, y in m, yaw in rad.
WORKSPACE = {"x": workspace.RANDOM_X_M, "y": workspace.RANDOM_Y_M, "yaw": workspace.RANDOM_YAW_RAD}

# Good offsets (m, robot frame) from the true bounding box's surface centre (side: the +y face, top: the top
# face), per object and style: where the true palm stood, on average over the two stage-1 positions, at the
# centres of the success regions ``graspling fidelity`` measured (per-axis scans, 1 cm steps, the body's
# miss added back: docs/fidelity.md); an axis no scan held on, and the novel objects (not scanned), take the
# caregiver rule fitted to those regions. Stage 1 of the experiment has to find them; they are here so the
# reliability table, the maps, the fidelity scans and the bench start from them. The side grasp holds an
# object between the opposed thumb (wrist end of the palm) and the fingers, so the palm sits 3-4 cm nearer
# the robot than the face centre; the top grasp too, 2.5-4.5 cm for the wide objects (the thumb comes down
# behind them), ~1 cm for the narrow and round ones.
GOOD_OFFSETS: dict[str, dict[str, tuple[float, float, float]]] = {
    "soup_can": {"side": (0.035, -0.005, 0.015), "top": (0.03, -0.01, 0.005)},
    "juice_box": {"side": (0.04, 0.0, 0.015), "top": (0.025, -0.005, 0.005)},
    "tennis_ball": {"side": (0.035, 0.005, 0.015), "top": (0.02, 0.01, 0.0)},
    "water_bottle": {"side": (0.035, 0.005, 0.01), "top": (0.03, -0.01, -0.01)},
    "cup": {"side": (0.04, 0.005, 0.0), "top": (0.04, -0.01, 0.0)},
    "tea_box": {"side": (0.035, -0.015, 0.01), "top": (0.025, -0.02, -0.01)},
    "spray_can": {"side": (0.04, 0.015, 0.0), "top": (0.035, -0.005, -0.005)},
    "toy_block": {"side": (0.03, 0.0, 0.015), "top": (0.03, 0.0, 0.005)},
    "pill_bottle": {"side": (0.03, 0.01, 0.01), "top": (0.005, 0.01, -0.01)},
    "yogurt_pot": {"side": (0.035, 0.0, 0.02), "top": (0.035, -0.005, 0.01)},
    "coffee_can": {"side": (0.04, 0.005, 0.005), "top": (0.035, -0.015, 0.0)},
    "orange": {"side": (0.04, 0.005, 0.01), "top": (0.035, -0.01, 0.005)},
    "cracker_box": {"side": (0.045, 0.0, 0.01), "top": (0.04, -0.015, 0.005)},
    "shampoo": {"side": (0.04, 0.005, 0.0), "top": (0.03, -0.005, -0.005)},
    "small_cup": {"side": (0.035, 0.005, 0.01), "top": (0.03, -0.005, 0.0)},
}
# elsewhere (an object of another catalog): side 4 cm nearer the robot than the face centre (2 cm higher for
# objects under 9 cm); top 3 cm nearer the robot and 0.5 cm to its left
DEFAULT_OFFSET = {"side": (0.04, 0.0, 0.005), "top": (0.03, -0.005, 0.0)}

# "Bad" directions: 3 cm away from the good offset along each of the style's axes (robot frame).
BAD_STEPS = {
    "side": {
        "deep": (0.0, -0.03, 0.0),
        "far": (0.0, 0.03, 0.0),
        "forward": (-0.03, 0.0, 0.0),
        "back": (0.03, 0.0, 0.0),
        "high": (0.0, 0.0, 0.03),
        "low": (0.0, 0.0, -0.03),
    },
    "top": {
        "deep": (0.0, 0.0, -0.03),
        "high": (0.0, 0.0, 0.03),
        "forward": (-0.03, 0.0, 0.0),
        "back": (0.03, 0.0, 0.0),
        "left": (0.0, -0.03, 0.0),
        "right": (0.0, 0.03, 0.0),
    },
}


def good_offset(name: str, style: str, height: float | None = None) -> tuple[float, float, float]:
    """The measured good offset of an object and style (a default where none was measured).

    The default side grasp of an object lower than 9 cm aims 2 cm above mid-height: lower, the
    side-turned hand would touch the table.
    """
    if name in GOOD_OFFSETS and style in GOOD_OFFSETS[name]:
        return GOOD_OFFSETS[name][style]
    x, y, z = DEFAULT_OFFSET[style]
    if style == "side" and height is not None and height < 0.09:
        z += 0.02
    return (x, y, z)


@dataclass(frozen=True)
class Try:
    object: str
    style: str
    pose: tuple[float, float, float]  # x, y (m), yaw (rad)
    offset: tuple[float, float, float]  # m, what the reach used (good offset + jitter)
    seed: int
    label: str = "good"  # good, or the bad direction's name


@dataclass(frozen=True)
class Outcome:
    attempt: Try
    refused: str | None
    held: bool
    lift_m: float
    rose: bool
    shove_m: float | None = None  # how far the reach alone moved the object on the table (None: refused)

    @property
    def success(self) -> bool:
        return self.held and self.rose


# Settings from the command line (KEY=VALUE, parsed to whatever type the key takes), by target.
_overrides: dict[str, dict[str, Any]] = {"controller": {}, "world": {}, "trial": {}}
_robots = Robots(_overrides["world"], _overrides["controller"])  # one per seed in each process
TRIAL_SETTINGS = ("reach_s", "lift_s")  # run_trial's durations, settable as trial.KEY=VALUE
_catalog = load_catalog(DEFAULT_CATALOG)


def _run(attempt: Try, rose_m: float) -> Outcome:
    world, controller = _robots.get(attempt.seed)
    x, y, yaw = attempt.pose
    result: TrialResult = run_trial(
        world,
        controller,
        _catalog[attempt.object],
        (x, y),
        attempt.style,
        attempt.offset,
        yaw=yaw,
        fast=True,
        **_overrides["trial"],
    )
    lift = result.object_lift_m
    return Outcome(attempt, result.refused, result.held, lift, lift >= rose_m, result.reach_shove_m)


def _run_chunk(args: tuple[list[Try], float, dict[str, dict[str, Any]]]) -> list[Outcome]:
    attempts, rose_m, overrides = args
    for target, values in overrides.items():  # in place: the robots read these dicts
        _overrides[target].update(values)
    return [_run(attempt, rose_m) for attempt in attempts]


def run_tries(attempts: list[Try], rose_m: float = 0.03, workers: int = 1) -> list[Outcome]:
    """Run the tries here and in at most one worker process; outcomes in the order of ``attempts``."""
    if workers <= 0 or len(attempts) < 2:
        return _run_chunk((attempts, rose_m, _overrides))
    # interleave so both processes get a similar mix; the worker takes the odd ones
    mine, theirs = attempts[0::2], attempts[1::2]
    with multiprocessing.get_context("fork").Pool(1) as pool:
        pending = pool.apply_async(_run_chunk, ((theirs, rose_m, _overrides),))
        done_here = _run_chunk((mine, rose_m, _overrides))
        done_there = pending.get(timeout=3600)
    merged: list[Outcome] = []
    for index in range(len(attempts)):
        merged.append(done_here[index // 2] if index % 2 == 0 else done_there[index // 2])
    return merged


def _rounded(offset: np.ndarray) -> tuple[float, float, float]:
    """A try's offset (m): three floats, rounded to 0.01 mm."""
    x, y, z = (float(v) for v in offset.round(5))
    return x, y, z


def make_tries(
    names: list[str],
    styles: list[str],
    tries: int,
    jitter: float,
    seed: int = 0,
    offsets: dict[str, dict[str, tuple[float, float, float]]] | None = None,
    bad_tries: int = 0,
) -> list[Try]:
    """``tries`` random tries per object and style around its good offset (and ``bad_tries`` per bad step)."""
    table = offsets if offsets is not None else GOOD_OFFSETS
    attempts: list[Try] = []
    for name in names:
        for style in styles:
            base = np.asarray(
                table[name][style]
                if style in table.get(name, {})
                else good_offset(name, style, _catalog[name].size[2]),
                dtype=float,
            )
            rng = np.random.default_rng(np.random.SeedSequence([seed, sum(map(ord, name)), GRASP_STYLES.index(style)]))
            plan = [("good", np.zeros(3), tries)] + [
                (label, np.asarray(step), bad_tries) for label, step in BAD_STEPS[style].items()
            ]
            for label, step, count in plan:
                for index in range(count):
                    pose = (
                        float(rng.uniform(*WORKSPACE["x"])),
                        float(rng.uniform(*WORKSPACE["y"])),
                        float(rng.uniform(*WORKSPACE["yaw"])),
                    )
                    offset = base + step + rng.uniform(-jitter, jitter, 3)
                    attempts.append(Try(name, style, pose, _rounded(offset), seed=index, label=label))
    return attempts


def scan_tries(
    names: list[str], styles: list[str], grid: dict[str, list[float]], tries: int, jitter: float, seed: int = 0
) -> list[Try]:
    """``tries`` random tries at every offset of a grid (axis -> values; a missing axis keeps the good
    offset's value), labelled ``scan:x,y,z`` (cm), for picking the good offsets."""
    attempts: list[Try] = []
    for name in names:
        for style in styles:
            base = good_offset(name, style, _catalog[name].size[2])
            rng = np.random.default_rng(
                np.random.SeedSequence([seed, sum(map(ord, name)), GRASP_STYLES.index(style), 7])
            )
            for x in grid.get("x", [base[0]]):
                for y in grid.get("y", [base[1]]):
                    for z in grid.get("z", [base[2]]):
                        label = f"scan:{100 * x:+.1f},{100 * y:+.1f},{100 * z:+.1f}"
                        for index in range(tries):
                            pose = (
                                float(rng.uniform(*WORKSPACE["x"])),
                                float(rng.uniform(*WORKSPACE["y"])),
                                float(rng.uniform(*WORKSPACE["yaw"])),
                            )
                            offset = np.array([x, y, z]) + rng.uniform(-jitter, jitter, 3)
                            attempts.append(Try(name, style, pose, _rounded(offset), seed=index, label=label))
    return attempts


def print_scan(outcomes: list[Outcome]) -> None:
    cells: dict[tuple[str, str], dict[str, list[bool]]] = {}
    for outcome in outcomes:
        key = (outcome.attempt.object, outcome.attempt.style)
        cells.setdefault(key, {}).setdefault(outcome.attempt.label, []).append(outcome.success)
    for (name, style), labels in cells.items():
        ranked = sorted(labels.items(), key=lambda item: -np.mean(item[1]))
        print(f"{name:13s} {style:5s} " + "  ".join(f"{label[5:]}={np.mean(v):.0%}" for label, v in ranked[:6]))


def summarise(outcomes: list[Outcome]) -> dict[str, dict[str, dict[str, float]]]:
    """object -> style -> {n, success, held, rose, refused, agree, and per bad direction its success}."""
    table: dict[str, dict[str, dict[str, float]]] = {}
    for outcome in outcomes:
        cell = table.setdefault(outcome.attempt.object, {}).setdefault(outcome.attempt.style, {})
        label = outcome.attempt.label
        if label == "good":
            cell["n"] = cell.get("n", 0) + 1
            cell["success"] = cell.get("success", 0) + outcome.success
            cell["held"] = cell.get("held", 0) + outcome.held
            cell["rose"] = cell.get("rose", 0) + outcome.rose
            cell["refused"] = cell.get("refused", 0) + (outcome.refused is not None)
        else:
            cell[f"{label}_n"] = cell.get(f"{label}_n", 0) + 1
            cell[label] = cell.get(label, 0) + outcome.success
    return table


def agreement(outcomes: list[Outcome]) -> tuple[float, int]:
    """Share of executed tries (reach not refused) whose tactile verdict equals the truth, and their count."""
    executed = [o for o in outcomes if o.refused is None]
    if not executed:
        return float("nan"), 0
    return float(np.mean([o.held == o.rose for o in executed])), len(executed)


def print_table(outcomes: list[Outcome]) -> None:
    table = summarise(outcomes)
    bad_labels = sorted({o.attempt.label for o in outcomes if o.attempt.label != "good"})
    header = f"{'object':13s} {'style':5s} {'n':>3s} {'success':>8s} {'held':>5s} {'rose':>5s} {'refused':>7s}"
    print(header + "".join(f" {label:>8s}" for label in bad_labels))
    for name, styles in table.items():
        for style, cell in styles.items():
            n = int(cell.get("n", 0))
            line = (
                f"{name:13s} {style:5s} {n:3d} {cell.get('success', 0) / max(n, 1):8.0%} "
                f"{int(cell.get('held', 0)):5d} {int(cell.get('rose', 0)):5d} {int(cell.get('refused', 0)):7d}"
            )
            for label in bad_labels:
                count = int(cell.get(f"{label}_n", 0))
                line += f" {cell.get(label, 0) / count:8.0%}" if count else f" {'':>8s}"
            print(line)
    rate, executed = agreement(outcomes)
    good = [o for o in outcomes if o.attempt.label == "good"]
    print(
        f"overall success at good offsets {np.mean([o.success for o in good]):.1%} of {len(good)}; "
        f"tactile verdict agrees with the truth in {rate:.1%} of {executed} executed tries"
    )


OUTCOME_COLUMNS = ("refused", "held", "lift_m", "rose", "shove_m")  # what --json writes of each outcome


def shove_summary(outcomes: list[Outcome]) -> str:
    """How far the reaches alone moved their objects on the table: median, p90 and how many > 2 cm."""
    shoves = np.array([o.shove_m for o in outcomes if o.shove_m is not None])
    if not len(shoves):
        return "the reach moved the object: no reach ran"
    median, p90 = np.percentile(100 * shoves, [50, 90])
    return (
        f"the reach moved the object: median {median:.2f} cm, p90 {p90:.2f} cm, "
        f"{int((shoves > 0.02).sum())} of {len(shoves)} reaches over 2 cm"
    )


def _parse_override(text: str) -> tuple[str, str, object]:
    target, _, assignment = text.partition(".")
    key, _, value = assignment.partition("=")
    if target not in ("controller", "world", "trial") or not key or not value:
        raise argparse.ArgumentTypeError(
            f"--set wants controller.KEY=VALUE, world.KEY=VALUE or trial.KEY=VALUE, not {text!r}"
        )
    known = (
        set(TRIAL_SETTINGS)
        if target == "trial"
        else {f.name for f in fields(ControllerConfig if target == "controller" else WorldConfig)}
    )
    if key not in known:
        raise argparse.ArgumentTypeError(f"{target} config has no field {key!r}")
    python_spelling = {"True": "true", "False": "false", "None": "null"}
    try:
        parsed: object = json.loads(python_spelling.get(value, value))
    except json.JSONDecodeError:
        parsed = value  # a plain string
    return target, key, tuple(parsed) if isinstance(parsed, list) else parsed


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=__doc__.split("\n\n", 1)[1],
    )
    parser.add_argument("--objects", default="all", help="comma-separated catalog names, or all")
    parser.add_argument("--styles", default="side,top")
    parser.add_argument("--tries", type=int, default=20, help="tries per object and style at the good offset")
    parser.add_argument("--jitter", type=float, default=0.0075, help="m, uniform offset jitter per axis")
    parser.add_argument("--rose", type=float, default=0.03, help="m the object must really rise")
    parser.add_argument("--bad", type=int, default=0, metavar="N", help="tries per bad direction (3 cm off)")
    parser.add_argument("--offsets", type=Path, help="JSON {object: {style: [x, y, z]}} instead of GOOD_OFFSETS")
    parser.add_argument("--seed", type=int, default=0, help="draws the poses and jitters")
    parser.add_argument("--workers", type=int, default=1, choices=(0, 1), help="extra worker processes")
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        type=_parse_override,
        help="controller.KEY=VALUE, world.KEY=VALUE or trial.reach_s|lift_s=VALUE (tuning runs)",
    )
    parser.add_argument("--shove", action="store_true", help="also say how far the reaches moved the objects")
    parser.add_argument("--json", type=Path, help="write every outcome here")
    parser.add_argument("--scan", help="offset grid, e.g. 'x=-0.01,0,0.01;z=0,0.01' (m): tries per cell")
    arguments = parser.parse_args(argv)
    for target, key, value in arguments.overrides:
        _overrides[target][key] = value
    names = list(_catalog) if arguments.objects == "all" else arguments.objects.split(",")
    offsets = None
    if arguments.offsets:
        offsets = {
            name: {style: tuple(v) for style, v in styles.items()}
            for name, styles in json.loads(arguments.offsets.read_text()).items()
        }
    if arguments.scan:
        grid = {
            axis: [float(v) for v in values.split(",")]
            for axis, _, values in (part.partition("=") for part in arguments.scan.split(";"))
        }
        attempts = scan_tries(
            names, arguments.styles.split(","), grid, arguments.tries, arguments.jitter, arguments.seed
        )
    else:
        attempts = make_tries(
            names,
            arguments.styles.split(","),
            arguments.tries,
            arguments.jitter,
            arguments.seed,
            offsets,
            arguments.bad,
        )
    started = time.monotonic()
    outcomes = run_tries(attempts, arguments.rose, arguments.workers)
    if arguments.scan:
        print_scan(outcomes)
    else:
        print_table(outcomes)
    if arguments.shove:
        print(shove_summary(outcomes))
    print(f"{len(outcomes)} tries in {time.monotonic() - started:.0f} s wall")
    if arguments.json:
        arguments.json.write_text(
            json.dumps(
                [{**asdict(o.attempt), **{key: getattr(o, key) for key in OUTCOME_COLUMNS}} for o in outcomes],
                indent=0,
            )
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
