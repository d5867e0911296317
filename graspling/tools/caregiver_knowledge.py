"""The simulated caregiver's knowledge of each object: made from a scan, and checked.

A person who guides a robot's hand knows where *this* object grasps. The simulated person's knowledge is
measured, never hand-set: the success regions of every training object at the two stage-1 positions and
two more, scanned by ``graspling fidelity`` (docs/fidelity.md, "Success regions"), kept per style, object
and position (:mod:`graspling.shared.caregiver_knowledge`). Three ways in:

    graspling knowledge --from-fidelity docs/fidelity/fidelity.json   # -> caregiver-sim's knowledge.json
    graspling knowledge --scan --catalog other.yaml --out knowledge.json
    graspling knowledge --check --poses 40 --json                    # first-correction success per style

``--from-fidelity`` reads a fidelity run (no simulation); ``--scan`` runs its success regions and
perception for a catalog's training objects (no workspace map: about 0.35 CPU s per trial, 76 trials per
object and position); ``--check`` runs the person on the bus-free lab — each training object at random
poses of the experiment's band, the robot's reach from the perceived grasp surface plus the middle of
the stage-1 range, then the person's correction, the grasp and the lift — and prints the share of first
corrections whose grasp held, per style (``--json``: JSON alone on stdout).
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from graspling.json_stdout import CommandFailed
from graspling.shared import workspace
from graspling.shared.caregiver_knowledge import (
    KNOWLEDGE_FILE,
    Knowledge,
    KnowledgeError,
    RegionEntry,
    catalog_digest,
    load_knowledge,
    save_knowledge,
)
from graspling.shared.catalog import CatalogError, ObjectSpec, load_catalog
from graspling.shared.vocabulary import GRASP_STYLES

AXES = ("x", "y", "z")
# beside the two stage-1 positions, the frozen lab's scan measured these two (docs/fidelity.md): opposite
# corners of the experiment's band of random poses, so every random pose lies between measured ones
EXTRA_POSITIONS = ((-0.45, -0.03), (-0.33, 0.0))


def knowledge_from_regions(
    regions: dict[str, Any], perception: list[dict[str, Any]], sizes: dict[str, list[float]], about: dict[str, Any]
) -> Knowledge:
    """The knowledge in a fidelity measurement: ``regions`` as its figures' ``success_regions`` (style ->
    object -> "x,y" -> axis -> centre_cm, true_palm_centre_cm, width_cm), ``perception`` its rows (object,
    position, and per style the perceived minus true surface centre, cm), ``sizes`` the objects' extents (m).

    A region whose scan held nowhere on some axis says nothing of where the palm should go: left out (the
    person falls back on the rule for that object there)."""
    perceived = {(row["object"], round(row["position"][0], 4), round(row["position"][1], 4)): row for row in perception}
    entries = []
    for style, objects in regions.items():
        for name, positions in objects.items():
            for label, axes in positions.items():
                centre = [axes.get(axis, {}).get("true_palm_centre_cm") for axis in AXES]
                commanded = [axes.get(axis, {}).get("centre_cm") for axis in AXES]
                width = [axes.get(axis, {}).get("width_cm") for axis in AXES]
                if any(value is None or not math.isfinite(value) for value in centre + commanded + width):
                    continue
                x, y = (float(v) for v in label.split(","))
                seen = perceived.get((name, round(x, 4), round(y, 4)), {}).get(style)
                # the label a stage-1 teacher gives from the perceived surface: the commanded centre less what
                # perception moved that surface by
                label_centre = (
                    None if seen is None else tuple(c / 100 - e / 100 for c, e in zip(commanded, seen, strict=True))
                )
                entries.append(
                    RegionEntry(
                        style=style,
                        object=name,
                        size_m=_triple(sizes[name]),
                        position=(x, y),
                        true_palm_centre_m=_triple([v / 100 for v in centre]),
                        width_m=_triple([v / 100 for v in width]),
                        label_centre_m=None if label_centre is None else _triple(label_centre),
                    )
                )
    if not entries:
        raise KnowledgeError("the measurement holds no success region with a held centre on every axis")
    return Knowledge(entries, about)


def from_fidelity(path: Path) -> Knowledge:
    """The knowledge in a ``graspling fidelity`` run's fidelity.json."""
    data = json.loads(path.read_text())
    regions = (data.get("figures") or {}).get("success_regions") or {}
    from graspling.services.icub_sim.catalog import DEFAULT_CATALOG

    about = {
        "made": time.strftime("%Y-%m-%d"),
        "from": str(path),
        "command": data.get("command"),
        "commit": data.get("commit"),
        "catalog": "icub-sim's",
        "catalog_sha256": catalog_digest(DEFAULT_CATALOG),
    }
    return knowledge_from_regions(regions, data.get("perception") or [], data.get("object_sizes_m") or {}, about)


def scan(
    catalog: Path | None,
    sims: int,
    seed: int = 0,
    progress: bool = False,
    positions: tuple[tuple[float, float], ...] = EXTRA_POSITIONS,
    step_m: float = 0.01,
) -> Knowledge:
    """Scan the success regions and perception of a catalog's training objects (``graspling fidelity``'s
    measurement without its workspace map) at the stage-1 positions and ``positions``, each axis in steps of
    ``step_m`` over +-3 cm, and make the knowledge of them."""
    from graspling.fidelity import measure
    from graspling.fidelity.command import progress_bars
    from graspling.fidelity.config import FidelityConfig
    from graspling.services.icub_sim.catalog import DEFAULT_CATALOG

    path = catalog or DEFAULT_CATALOG
    specs = load_catalog(path)  # a bad catalog says so before any process starts
    config = FidelityConfig(
        catalog=str(path),
        workspace=False,
        positions=positions,
        extra_positions=0,
        scan_step_m=step_m,
        sims=sims,
        seed=seed,
    )
    started = time.monotonic()
    bars = progress_bars(progress)
    measurement = measure.measure(config, bars)
    bars("", 0)  # close the last bar
    about = {
        "made": time.strftime("%Y-%m-%d"),
        "from": "scan",
        "catalog": str(path),
        "catalog_sha256": catalog_digest(path),
        "positions": [list(p) for p in measurement.positions],
        "scan_step_m": step_m,
        "trials": len({row["job"] for row in measurement.scans}),
        "seconds": round(time.monotonic() - started, 1),
    }
    sizes = {name: list(spec.size) for name, spec in specs.items()}
    return knowledge_from_regions(measure.success_regions(measurement), measurement.perception, sizes, about)


# ------------------------------------------------------------------------------------------ check


@dataclass(frozen=True)
class CheckJob:
    """One first correction to check: an object at a pose, a style, and the person's seed."""

    object: str
    style: str
    pose: tuple[float, float, float]


_check_state: dict[str, Any] = {}


def _check_worker(knowledge_path: str | None, catalog: str | None, seed: int, noise_m: float, max_pushes: int) -> None:
    from graspling.services.caregiver_sim.caregiver import Caregiver, CaregiverSettings
    from graspling.services.caregiver_sim.rules import load_rules
    from graspling.services.icub_sim.catalog import DEFAULT_CATALOG
    from graspling.services.icub_sim.trial import Robots

    specs = load_catalog(Path(catalog) if catalog else DEFAULT_CATALOG)
    knowledge = load_knowledge(knowledge_path)
    settings = CaregiverSettings(noise_m=noise_m, seed=seed, max_pushes=max_pushes)
    warnings: list[str] = []
    _check_state.update(
        robots=Robots(),
        specs=specs,
        catalog=Path(catalog) if catalog else None,
        caregiver=Caregiver(load_rules(), settings, knowledge, warnings.append),
        warnings=warnings,
    )


def _check_one(job: CheckJob) -> dict[str, Any]:
    from graspling.fidelity.perception import perception_error
    from graspling.services.caregiver_sim.caregiver import Caregiver
    from graspling.services.icub_sim.safety import Refused
    from graspling.services.icub_sim.trial import true_surface_centre
    from graspling.shared.catalog import has_round_footprint
    from graspling.shared.errors import RpcError

    world, controller = _check_state["robots"].get(0)  # the experiment's body: icub-sim's WorldConfig seed
    spec: ObjectSpec = _check_state["specs"][job.object]
    caregiver: Caregiver = _check_state["caregiver"]
    caregiver.round_objects[spec.name] = has_round_footprint(spec.shape, spec.size)
    x, y, yaw = job.pose
    controller.reset()
    position, _ = world.place(spec, x, y, yaw)
    placed = np.asarray(position, dtype=float)
    seen = perception_error(spec.name, x, y, yaw, _check_state["catalog"])[job.style]
    operator_offset = _operator_offset(job.style)
    target = true_surface_centre(spec, placed, yaw, job.style) + seen + operator_offset
    result: dict[str, Any] = {"object": job.object, "style": job.style, "pose": list(job.pose)}
    try:
        controller.reach(target, job.style, 1.5)
    except Refused as refusal:
        return {**result, "outcome": "reach_refused", "reason": str(refusal)}
    arm = _SimArm(world, controller)
    try:
        caregiver.correct(arm, job.style, 0, placed)  # type: ignore[arg-type]
    except RpcError as error:
        controller.reset()
        return {**result, "outcome": "refused", "reason": f"{error.code}: {error.message}"}
    spot, source = caregiver.spot(job.style, arm.truth())
    controller.grasp()
    try:
        lift = controller.lift(duration_s=1.0)
    except Refused as refusal:
        controller.reset()
        return {**result, "outcome": "lift_refused", "reason": str(refusal), "source": source}
    controller.reset()
    return {
        **result,
        "outcome": "held" if lift.held else "not_held",
        "held": bool(lift.held),
        "rose": bool(lift.object_rose),
        "source": source,
    }


def _operator_offset(style: str) -> np.ndarray:
    """Where the operator's stage 1 reaches before the person moves the hand (the coordinator's
    OperatorExplorer, from the perceived surface)."""
    from graspling.services.coordinator.experiment.exploration import operator_start
    from graspling.services.coordinator.experiment.plan import default_offset_ranges

    return operator_start(default_offset_ranges()[style])


class _SimArm:
    """The caregiver's Arm on the bus-free lab: the world's truth, the controller's palm and reach."""

    def __init__(self, world: Any, controller: Any) -> None:
        self.world = world
        self.controller = controller

    def truth(self) -> Any:
        from graspling.shared import messages as m

        spec = self.world.object_spec
        position, orientation = self.world.object_pose()
        return m.WorldTruth(
            scene_seq=self.world.scene_seq,
            object=spec.name,
            object_height_m=self.world.object_height(),
            joint_offsets=np.zeros(7),
            object_position=position,
            object_orientation=orientation,
            object_size=np.array(spec.size),
            palm_position=self.world.true_palm()[:3, 3].copy(),
            torso_offsets=np.zeros(3),
        )

    def palm_estimate(self) -> np.ndarray:
        return np.asarray(self.controller.palm_estimate()[:3, 3], dtype=float)

    def reach(self, target: np.ndarray, style: str, duration_s: float) -> Any:
        from graspling.services.icub_sim.safety import Refused
        from graspling.shared import messages as m
        from graspling.shared.errors import RpcError

        try:
            result = self.controller.reach(np.asarray(target, dtype=float), style, duration_s)
        except Refused as refusal:
            raise RpcError(refusal.code, str(refusal)) from None
        return m.ReachReply(
            reached=result.reached,
            error_m=result.error_m,
            palm_position=result.palm[:3, 3].copy(),
            palm_orientation=np.array([0.0, 0.0, 0.0, 1.0]),
        )


def check_jobs(names: list[str], poses: int, seed: int) -> list[CheckJob]:
    """``poses`` random poses per style in the experiment's band, the training objects ``names`` in turn
    (those the person has no region of too: they go by the rule, and the check counts them)."""
    jobs = []
    for style in GRASP_STYLES:
        rng = np.random.default_rng([seed, GRASP_STYLES.index(style), 7])
        for index in range(poses):
            pose = (
                float(rng.uniform(*workspace.RANDOM_X_M)),
                float(rng.uniform(*workspace.RANDOM_Y_M)),
                float(rng.uniform(*workspace.RANDOM_YAW_RAD)),
            )
            jobs.append(CheckJob(names[index % len(names)], style, pose))
    return jobs


def check(
    knowledge_path: Path | None,
    poses: int,
    sims: int,
    seed: int = 0,
    noise_m: float = 0.003,
    catalog: Path | None = None,
    max_pushes: int = 3,
) -> dict[str, Any]:
    """The person's first corrections at ``poses`` random poses per style: how many held, and why not."""
    from graspling.services.icub_sim.catalog import DEFAULT_CATALOG

    load_knowledge(knowledge_path)  # a file that cannot be read says so before any process starts
    training = [name for name, spec in load_catalog(catalog or DEFAULT_CATALOG).items() if spec.set == "training"]
    jobs = check_jobs(training, poses, seed)
    args = (
        None if knowledge_path is None else str(knowledge_path),
        None if catalog is None else str(catalog),
        seed,
        noise_m,
        max_pushes,
    )
    started = time.monotonic()
    if sims <= 1:
        _check_worker(*args)
        results = [_check_one(job) for job in jobs]
    else:
        with multiprocessing.get_context("fork").Pool(sims, initializer=_check_worker, initargs=args) as pool:
            results = pool.map(_check_one, jobs, chunksize=1)
    out: dict[str, Any] = {
        "max_pushes": max_pushes,
        "poses_per_style": poses,
        "noise_m": noise_m,
        "seconds": round(time.monotonic() - started, 1),
    }
    for style in GRASP_STYLES:
        rows = [r for r in results if r["style"] == style]
        held = sum(r["outcome"] == "held" for r in rows)
        outcomes: dict[str, int] = {}
        for row in rows:
            outcomes[row["outcome"]] = outcomes.get(row["outcome"], 0) + 1
        out[style] = {
            "first_correction_success": held / len(rows) if rows else None,
            "held": held,
            "n": len(rows),
            "outcomes": outcomes,
            "by_rule": sum(r.get("source") == "rule" for r in rows),
            "failures": [r for r in rows if r["outcome"] != "held"],
        }
    return out


# ------------------------------------------------------------------------------------------- main


def _triple(values: Any) -> tuple[float, float, float]:
    x, y, z = (float(v) for v in values)
    return x, y, z


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.check:
            knowledge = Path(args.knowledge) if args.knowledge else None
            catalog = Path(args.catalog) if args.catalog else None
            result = check(knowledge, args.poses, args.sims, args.seed, args.noise_m, catalog, args.max_pushes)
            _say_check(result, args.json)
            return 0
        if args.from_fidelity:
            knowledge_made = from_fidelity(Path(args.from_fidelity))
        elif args.scan:
            catalog = Path(args.catalog) if args.catalog else None
            knowledge_made = scan(catalog, args.sims, args.seed, not args.json, step_m=args.step_m)
        else:
            raise CommandFailed("usage", "say what to do: --from-fidelity FILE, --scan or --check", exit_code=2)
    except (KnowledgeError, CatalogError, OSError, ValueError) as error:
        raise CommandFailed("bad_input", str(error), exit_code=2) from None
    out = Path(args.out)
    save_knowledge(knowledge_made, out)
    counts = {style: len(knowledge_made.objects(style)) for style in GRASP_STYLES}
    if args.json:
        print(json.dumps({"out": str(out), "regions": len(knowledge_made.entries), "objects": counts}))
    print(f"wrote {out}: {len(knowledge_made.entries)} regions, objects per style {counts}", file=sys.stderr)
    return 0


def _say_check(result: dict[str, Any], as_json: bool) -> None:
    if as_json:
        print(json.dumps(result))
    for style in GRASP_STYLES:
        row = result[style]
        print(
            f"{style}: first correction held {row['held']} of {row['n']} "
            f"({100 * (row['first_correction_success'] or 0):.1f} %); outcomes {row['outcomes']}; "
            f"by the rule {row['by_rule']}",
            file=sys.stderr,
        )


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="graspling knowledge",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    what = parser.add_mutually_exclusive_group()
    what.add_argument("--from-fidelity", metavar="FIDELITY_JSON", help="make it from a graspling fidelity run")
    what.add_argument("--scan", action="store_true", help="scan the catalog's training objects and make it")
    what.add_argument("--check", action="store_true", help="check the first-correction success of --knowledge")
    parser.add_argument("--catalog", help="the objects' catalog (default icub-sim's)")
    parser.add_argument("--out", default=str(KNOWLEDGE_FILE), help="where to write it (default: caregiver-sim's own)")
    parser.add_argument("--knowledge", help="the knowledge --check checks (default: caregiver-sim's own)")
    parser.add_argument("--poses", type=int, default=40, help="--check: random poses per style")
    parser.add_argument("--sims", type=int, default=2, help="simulated robots (processes)")
    parser.add_argument("--seed", type=int, default=0, help="the body (as fidelity's) and the check's poses")
    parser.add_argument("--noise-m", type=float, default=0.003, help="--check: the person's noise (m, per axis)")
    parser.add_argument("--max-pushes", type=int, default=3, help="--check: the person's pushes per correction")
    parser.add_argument("--step-m", type=float, default=0.01, help="--scan: each axis over +-3 cm in these steps (m)")
    parser.add_argument("--json", action="store_true", help="JSON alone on stdout")
    return parser


if __name__ == "__main__":
    raise SystemExit(main())
