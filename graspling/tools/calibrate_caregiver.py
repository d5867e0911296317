"""Calibrate the caregiver's grasp rules in simulation: where must the palm be for a grasp to hold?

    graspling up --only icub-sim &                 # any icub-sim on the bus
    python -m graspling.tools.calibrate_caregiver --out services/caregiver_sim/calibration.yaml

For each style and each calibration object (placed at the stage-1 positions), the person's own way of
moving the hand (:class:`~graspling.services.caregiver_sim.caregiver.Caregiver`, without noise) puts the
true palm at each point of a grid of offsets from the true bounding box's surface centre; the robot grasps
and lifts; the ground truth says whether the object rose. The rule's base is the grid point with the most
successes in its neighbourhood, over all objects (the centre of the region where grasps hold, not its edge); with
``--per-size`` each object's own best point is regressed on the object's extent along the fingers. Finally the rule
is checked with the person's 3 mm of noise on every calibration object, and the check goes into the file.
Only the bus is used (world/place, world/truth, icub/*): the caregiver never imports the simulator.

The shipped rules are fitted instead to the success regions ``graspling fidelity`` measured (no bus):

    graspling fidelity --out runs/fidelity
    python -m graspling.tools.calibrate_caregiver --from-fidelity runs/fidelity/fidelity.json

For each style, every training object's region centre at every measured position — where the *true* palm
stood when grasps held (the scan's commanded centre plus the body's miss, ``true_palm_centre_cm``) — is a
sample, and :func:`~graspling.services.caregiver_sim.rules.fit_rule` fits ``base + per_size @ extents`` (and the
side style's floor) to them: where a person who has handled these objects puts the hand, wherever they stand.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from graspling.services.caregiver_sim.caregiver import Caregiver, CaregiverSettings
from graspling.services.caregiver_sim.rules import (
    CALIBRATION_FILE,
    GraspRule,
    RegionCentre,
    fit_rule,
    load_rules,
    rotated_extents,
    save_rules,
    standing_offset,
)
from graspling.services.caregiver_sim.service import BusArm
from graspling.shared import keys, workspace
from graspling.shared import messages as m
from graspling.shared.bus import Bus, temporary_bus
from graspling.shared.clients import default_owner
from graspling.shared.config import add_bus_arguments, bus_config_from
from graspling.shared.errors import RpcError
from graspling.shared.grasp_surface import grasp_style

OWNER = default_owner("calibrate-caregiver")  # this tool's id on the arm's lease (every motion carries it)
STAGE1_POSITIONS = workspace.FIXED_POSITIONS  # m, where the coordinator's stage 1 places the objects
DEFAULT_GRID = {  # m, per style: offsets tried along x, y, z from the true surface centre
    "side": (np.linspace(-0.02, 0.02, 5), np.linspace(-0.035, 0.005, 5), np.linspace(-0.02, 0.02, 5)),
    "top": (np.linspace(-0.03, 0.01, 5), np.linspace(-0.02, 0.02, 5), np.linspace(-0.015, 0.015, 5)),
}


@dataclass
class Outcome:
    style: str
    object: str
    position: tuple[float, float]
    offset: tuple[float, float, float]
    held: bool  # tactile
    rose: bool  # ground truth
    palm_error_m: float  # true palm to the aimed-at spot after the caregiver's pushes


def run_one(
    bus: Bus,
    arm: BusArm,
    caregiver: Caregiver,
    style: str,
    obj: str,
    position: tuple[float, float],
    rose_threshold_m: float = 0.03,
) -> tuple[bool, bool, float]:
    """Place, reach near the spot, let the (noiseless or noisy) caregiver put the palm there, grasp, lift."""
    bus.call(keys.WORLD_PLACE, m.PlaceRequest(object=obj, x=position[0], y=position[1], yaw=0.0))
    truth = arm.truth()
    spot = caregiver.rules[style].palm_target(truth, style, caregiver.round_objects.get(obj, False))
    grasp = grasp_style(style)  # never raises: palm_target has taken the style, so it is side or top
    try:
        arm.reach(spot, grasp, 2.0)
        caregiver.correct(arm, grasp)
        bus.call(keys.HAND_GRASP, m.GraspRequest(owner=OWNER))
        lift = bus.call(keys.ARM_LIFT, m.LiftRequest(owner=OWNER))
        rose = arm.truth().object_height_m > rose_threshold_m
        held = bool(lift.held)
    except RpcError:
        held = rose = False
    error = caregiver.last.final_error_m if caregiver.last else float("nan")
    bus.call(keys.HAND_OPEN, m.MotionRequest(owner=OWNER))
    bus.call(keys.ARM_HOME, m.MotionRequest(owner=OWNER))
    return held, bool(rose), error


def sweep(
    bus: Bus,
    style: str,
    objects: list[str],
    positions: list[tuple[float, float]],
    grid: tuple[np.ndarray, np.ndarray, np.ndarray],
    progress: bool = True,
) -> list[Outcome]:
    """Every grid offset on every object and position, with a noiseless caregiver."""
    arm = BusArm(bus).acting_for(OWNER)
    shapes = arm.shapes()
    outcomes = []
    points = list(itertools.product(*grid))
    total = len(points) * len(objects) * len(positions)
    started = time.monotonic()
    for obj, position in itertools.product(objects, positions):
        for offset in points:
            rule = GraspRule(np.array(offset))
            caregiver = Caregiver({style: rule}, CaregiverSettings(noise_m=0.0))
            caregiver.round_objects = shapes
            held, rose, error = run_one(bus, arm, caregiver, style, obj, position)
            x, y, z = (float(v) for v in offset)  # a point of the three-axis grid
            outcomes.append(Outcome(style, obj, position, (x, y, z), held, rose, error))
            if progress and len(outcomes) % 25 == 0:
                rate = len(outcomes) / (time.monotonic() - started)
                print(
                    f"  {style}: {len(outcomes)}/{total} ({rate:.2f} trials/s, {sum(o.rose for o in outcomes)} held)",
                    file=sys.stderr,
                    flush=True,
                )
    return outcomes


def best_offset(outcomes: list[Outcome], grid: tuple[np.ndarray, np.ndarray, np.ndarray]) -> tuple[np.ndarray, float]:
    """The grid point whose neighbourhood (itself and the 26 around it) held most often, and that rate."""
    shape = tuple(len(axis) for axis in grid)
    successes = np.zeros(shape)
    counts = np.zeros(shape)
    cells = itertools.product(*(range(n) for n in shape))
    index = {tuple(round(v, 6) for v in point): idx for point, idx in zip(itertools.product(*grid), cells, strict=True)}
    for outcome in outcomes:
        idx = index[tuple(round(v, 6) for v in outcome.offset)]
        successes[idx] += outcome.rose
        counts[idx] += 1
    padded_s = np.pad(successes, 1)
    padded_c = np.pad(counts, 1)
    smooth_s = sum(
        (
            np.roll(np.roll(np.roll(padded_s, i, 0), j, 1), k, 2)
            for i in (-1, 0, 1)
            for j in (-1, 0, 1)
            for k in (-1, 0, 1)
        ),
        start=np.zeros_like(padded_s),
    )[1:-1, 1:-1, 1:-1]
    smooth_c = sum(
        (
            np.roll(np.roll(np.roll(padded_c, i, 0), j, 1), k, 2)
            for i in (-1, 0, 1)
            for j in (-1, 0, 1)
            for k in (-1, 0, 1)
        ),
        start=np.zeros_like(padded_c),
    )[1:-1, 1:-1, 1:-1]
    # the point itself must hold too: the neighbourhood only breaks ties toward the region's middle
    own = np.divide(successes, counts, out=np.zeros(shape), where=counts > 0)
    score = own + np.divide(smooth_s, smooth_c, out=np.zeros(shape), where=smooth_c > 0)
    best = np.unravel_index(int(np.argmax(score)), shape)
    return np.array([grid[axis][best[axis]] for axis in range(3)]), float(own[best])


def per_size_rule(
    outcomes: list[Outcome], grid: tuple[np.ndarray, np.ndarray, np.ndarray], extents: dict[str, np.ndarray]
) -> tuple[np.ndarray, np.ndarray, dict[str, list[float]]]:
    """Base and per-size terms from each object's own best grid point, regressed on its extent along x.

    icub-sim's success regions move with the object's size along the fingers (robot x, docs/icub-sim.md):
    a wider object must sit farther from the knuckles. So every axis of the offset gets a slope on the
    object's x extent (the other extents are left out: with a handful of objects they would overfit).
    Returns (base, per_size 3 x 3 with only column 0 set, each object's best offset).
    """
    best = {}
    for name in sorted({o.object for o in outcomes}):
        offset, own = best_offset([o for o in outcomes if o.object == name], grid)
        if own > 0:  # an object nothing held on says nothing about where the palm should go
            best[name] = offset
    if len(best) < 2:
        base, _ = best_offset(outcomes, grid)
        return base, np.zeros((3, 3)), {name: [float(v) for v in off] for name, off in best.items()}
    sizes = np.array([extents[name][0] for name in best])
    offsets = np.array(list(best.values()))
    design = np.column_stack([np.ones(len(sizes)), sizes - sizes.mean()])
    coefficients, *_ = np.linalg.lstsq(design, offsets, rcond=None)  # (2, 3): intercept and slope per axis
    slope = coefficients[1]
    per_size = np.zeros((3, 3))
    per_size[:, 0] = slope
    base = coefficients[0] - slope * sizes.mean()
    return base, per_size, {name: [float(v) for v in off] for name, off in best.items()}


def check(
    bus: Bus,
    rules: dict[str, GraspRule],
    objects: list[str],
    positions: list[tuple[float, float]],
    noise_m: float,
    repeats: int,
) -> dict[str, dict[str, float]]:
    """The rules with the person's noise: success rate per style over objects x positions x repeats."""
    arm = BusArm(bus).acting_for(OWNER)
    shapes = arm.shapes()
    out = {}
    for style in rules:
        caregiver = Caregiver(rules, CaregiverSettings(noise_m=noise_m, seed=1))
        caregiver.round_objects = shapes
        results = [
            run_one(bus, arm, caregiver, style, obj, position)
            for obj, position, _ in itertools.product(objects, positions, range(repeats))
        ]
        out[style] = {
            "trials": len(results),
            "held_rate": float(np.mean([r[1] for r in results])),
            "tactile_rate": float(np.mean([r[0] for r in results])),
            "mean_palm_error_mm": float(1000 * np.nanmean([r[2] for r in results])),
        }
    return out


def regions_from_fidelity(path: Path) -> dict[str, list[RegionCentre]]:
    """The success-region centres of a ``graspling fidelity`` run, per style, in the true palm's frame (m).

    A region whose scan held nowhere on some axis says nothing of where the palm should go: it is left out.
    """
    data = json.loads(Path(path).read_text())
    sizes = data.get("object_sizes_m") or {}
    regions: dict[str, list[RegionCentre]] = {}
    for style, objects in (data.get("figures", {}).get("success_regions") or {}).items():
        for name, positions in objects.items():
            if name not in sizes:
                raise ValueError(f"{path}: no size for {name} (object_sizes_m)")
            for label, axes in positions.items():
                centre = [axes.get(axis, {}).get("true_palm_centre_cm") for axis in ("x", "y", "z")]
                width = [axes.get(axis, {}).get("width_cm") for axis in ("x", "y", "z")]
                if any(value is None for value in centre + width):
                    continue
                x, y = (float(v) for v in label.split(","))
                regions.setdefault(style, []).append(
                    RegionCentre(
                        name,
                        (x, y),
                        np.asarray(sizes[name], dtype=float),
                        np.asarray(centre, dtype=float) / 100.0,
                        np.asarray(width, dtype=float) / 100.0,
                    )
                )
    if not regions:
        raise ValueError(f"{path}: no success regions with a held centre on every axis")
    return regions


def region_contains(rule: GraspRule, region: RegionCentre) -> bool:
    """Whether the rule's spot for the region's object lies inside the measured region on every axis."""
    offset = standing_offset(rule, region.extents)
    return bool(np.all(np.abs(offset - region.centre) <= region.width / 2 + 1e-9))


def rules_from_fidelity(path: Path) -> dict[str, GraspRule]:
    """A grasp rule per style fitted to a fidelity run's success regions, with what it was fitted to."""
    data = json.loads(Path(path).read_text())
    rules = {}
    for style, regions in regions_from_fidelity(path).items():
        rule = fit_rule(style, regions)
        inside = [region_contains(rule, region) for region in regions]
        rule.notes.update({"spot_inside_the_region": f"{sum(inside)} of {len(inside)} object-positions (every axis)"})
        rule.notes.update(
            {
                "fitted_to": f"graspling fidelity success regions, commit {data.get('commit')}",
                "command": data.get("command", ""),
                "objects": sorted({region.object for region in regions}),
                "positions": [list(position) for position in sorted({region.position for region in regions})],
            }
        )
        rules[style] = rule
    return rules


def main(argv: list[str] | None = None) -> int:
    """Fit the rules (to a fidelity run, or by a sweep over the bus), or check the ones in ``--out``."""
    args = _parser().parse_args(argv)
    if args.from_fidelity:
        return _fit_to_fidelity(args)
    with temporary_bus(bus_config_from(args)) as bus:
        catalog = bus.call(keys.WORLD_OBJECTS, m.Empty()).objects
        training = [o for o in catalog if o.set == "training"]
        names = [n for n in args.objects.split(",") if n] or _spread(training, 3)
        if args.check_only:
            _check_only(bus, args, names)
            return 0
        _sweep_and_check(bus, args, catalog, names)
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m graspling.tools.calibrate_caregiver",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--styles", default="side,top")
    parser.add_argument("--objects", default="", help="comma-separated (default: 3 training objects of the catalog)")
    parser.add_argument("--positions", type=int, default=1, help="how many stage-1 positions the sweep uses")
    parser.add_argument(
        "--check-only",
        action="store_true",
        help="no sweep: check the rules already in --out with the noise, and record the check",
    )
    parser.add_argument(
        "--per-size",
        action="store_true",
        help="fit each object's best point against its x extent (needs >= 2 objects that held)",
    )
    parser.add_argument(
        "--from-fidelity",
        metavar="FIDELITY_JSON",
        help="no bus: fit the rules to the success regions of a `graspling fidelity` run (its fidelity.json)",
    )
    parser.add_argument("--out", default=str(CALIBRATION_FILE))
    parser.add_argument("--check-repeats", type=int, default=2)
    parser.add_argument("--noise-m", type=float, default=0.003)
    parser.add_argument("--raw", help="also write every sweep outcome as JSON here")
    parser.add_argument(
        "--grid",
        action="append",
        default=[],
        metavar="STYLE=X0:X1:N,Y0:Y1:N,Z0:Z1:N",
        help="another grid for a style, in cm (e.g. to refine around a first sweep's best)",
    )
    add_bus_arguments(parser)
    return parser


def _fit_to_fidelity(args: argparse.Namespace) -> int:
    """No bus: fit the rules to the success regions of a fidelity run and write them to ``--out``."""
    fitted = rules_from_fidelity(Path(args.from_fidelity))
    for style, rule in fitted.items():
        print(
            f"{style}: base {np.round(100 * rule.base, 2).tolist()} cm, floor {rule.min_palm_height_m}, "
            f"fit rms {rule.notes['fit_rms_cm']} cm over {rule.notes['regions']} regions",
            file=sys.stderr,
        )
    save_rules(fitted, Path(args.out), {"made": time.strftime("%Y-%m-%d"), "from": str(args.from_fidelity)})
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


def _check_only(bus: Bus, args: argparse.Namespace, names: list[str]) -> None:
    """Check the rules already in ``--out`` with the person's noise and record the check there."""
    loaded_rules = load_rules(Path(args.out))
    checked = check(bus, loaded_rules, names, list(STAGE1_POSITIONS), args.noise_m, args.check_repeats)
    header = yaml.safe_load(Path(args.out).read_text()).get("about", {})
    for style, result in checked.items():
        rounded = {k: round(v, 3) for k, v in result.items()}
        loaded_rules[style].notes["check_with_noise"] = {
            "noise_m": args.noise_m,
            "objects": list(names),
            "positions": [list(p) for p in STAGE1_POSITIONS],
            **rounded,
        }
        print(
            f"{style}: with {1000 * args.noise_m:.0f} mm noise: {result['held_rate']:.0%} held over "
            f"{result['trials']:.0f} trials",
            file=sys.stderr,
        )
    save_rules(loaded_rules, Path(args.out), header)


def _sweep_and_check(bus: Bus, args: argparse.Namespace, catalog: list[m.CatalogObject], names: list[str]) -> None:
    """Sweep each style's grid, fit its rule, check every rule with the noise and write them to ``--out``."""
    positions = list(STAGE1_POSITIONS[: args.positions])
    rules: dict[str, GraspRule] = {}
    raw = []
    grids = dict(DEFAULT_GRID)
    for text in args.grid:
        style, _, axes = text.partition("=")
        parts = [axis.split(":") for axis in axes.split(",")]
        x_m, y_m, z_m = (np.linspace(float(a) / 100, float(b) / 100, int(n)) for a, b, n in parts)
        grids[style] = (x_m, y_m, z_m)
    for style in [s for s in args.styles.split(",") if s]:
        started = time.monotonic()
        grid = grids[style]
        outcomes = sweep(bus, style, names, positions, grid)
        raw += [o.__dict__ for o in outcomes]
        base, own = best_offset(outcomes, grid)
        per_size = np.zeros((3, 3))
        per_object: dict[str, list[float]] = {}
        if args.per_size:
            extents_by_name = {o.name: np.asarray(o.size, dtype=float) for o in catalog}
            base, per_size, per_object = per_size_rule(outcomes, grid, extents_by_name)
        held = float(np.mean([o.rose for o in outcomes]))
        agree = float(np.mean([o.rose == o.held for o in outcomes]))
        rules[style] = GraspRule(
            base,
            per_size,
            {
                "per_object_best_m": {name: [round(v, 4) for v in off] for name, off in per_object.items()},
                "objects": list(names),
                "positions": [list(p) for p in positions],
                "grid_points": len(outcomes),
                "grid_cm": [[round(100 * float(a[0]), 2), round(100 * float(a[-1]), 2), len(a)] for a in grid],
                "grid_success_rate": round(held, 3),
                "success_at_rule_point": round(own, 3),
                "tactile_truth_agreement": round(agree, 3),
                "sweep_s": round(time.monotonic() - started, 1),
            },
        )
        print(
            f"{style}: rule base {np.round(100 * base, 2).tolist()} cm; {own:.0%} of objects x positions held "
            f"there; {held:.0%} of the grid held",
            file=sys.stderr,
        )
    checked = check(bus, rules, names, list(STAGE1_POSITIONS), args.noise_m, args.check_repeats)
    for style, result in checked.items():
        rounded = {k: round(v, 3) for k, v in result.items()}
        rules[style].notes["check_with_noise"] = {"noise_m": args.noise_m, **rounded}
        print(
            f"{style}: with {1000 * args.noise_m:.0f} mm noise: {result['held_rate']:.0%} held over "
            f"{result['trials']:.0f} trials",
            file=sys.stderr,
        )
    extents = {
        o.name: [round(float(v), 4) for v in rotated_extents(o.size, np.array([0, 0, 0, 1.0]))]
        for o in catalog
        if o.name in names
    }
    save_rules(rules, Path(args.out), {"made": time.strftime("%Y-%m-%d"), "object_extents_m": extents})
    if args.raw:
        Path(args.raw).write_text(json.dumps(raw))


def _spread(objects: list[m.CatalogObject], count: int) -> list[str]:
    """Up to ``count`` objects of different shapes first (box, cylinder, sphere, mesh ...), catalog order."""
    chosen: list[str] = []
    for shape in ("box", "cylinder", "sphere", "mesh", "capsule"):
        for obj in objects:
            if obj.shape == shape and len(chosen) < count:
                chosen.append(obj.name)
                break
    for obj in objects:
        if len(chosen) >= count:
            break
        if obj.name not in chosen:
            chosen.append(obj.name)
    return chosen


if __name__ == "__main__":
    raise SystemExit(main())
