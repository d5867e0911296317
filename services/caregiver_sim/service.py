"""caregiver-sim on the bus: the simulated person of stage 2, answering ``caregiver/correct``.

    graspling run caregiver-sim                         # with the router of `graspling up`
    graspling run caregiver-sim --noise-m 0.005 --ns graspling/sim2

While the hand is held before the grasp, a correction looks at ``world/truth`` (where the object and the
palm really are), aims the palm at the centre of this object's measured success region there
(``knowledge.json``; the calibrated grasp rule's spot for an object without one), plus σ = 3 mm of
human imprecision,
and pushes the hand there with ``icub/right_arm/reach`` — the motion a push on a compliant arm would
cause. It pushes on the caller's behalf: each reach carries the request's ``owner`` (the caller's id on
the arm's lease), so the correction moves the arm under the caller's lease and is no second commander.
It answers the correction as the robot measured it (controller palm after − before). The logic lives in
:mod:`.caregiver`; the knowledge in ``knowledge.json``, the rules in ``calibration.yaml`` (see
docs/caregiver.md).
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from graspling.services.caregiver_sim.caregiver import Caregiver, CaregiverSettings
from graspling.services.caregiver_sim.rules import CALIBRATION_FILE, load_rules
from graspling.shared import keys
from graspling.shared import messages as m
from graspling.shared.bus import Bus, Latest
from graspling.shared.caregiver_knowledge import KNOWLEDGE_FILE, KnowledgeError, load_knowledge
from graspling.shared.catalog import has_round_footprint
from graspling.shared.clients import IcubClient, WorldClient
from graspling.shared.config import section, setting
from graspling.shared.errors import BAD_REQUEST, NOT_READY, CallFailed, RpcError
from graspling.shared.keys import AnyKey
from graspling.shared.runner import ServiceConfig, run_service
from graspling.shared.vocabulary import GRASP_STYLES, GraspStyle

log = logging.getLogger("graspling.caregiver")

SERVICE = "caregiver-sim"


@dataclass
class Config(ServiceConfig):
    """caregiver-sim's settings: the person (:class:`CaregiverSettings`) and the grasp rules."""

    person: CaregiverSettings = section(
        CaregiverSettings,
        flags={
            "noise_m": "m, std on each axis of where the person aims (eye-hand imprecision)",
            "max_pushes": "pushes per correction (push, look, push again)",
            "tolerance_m": "m: this close to the aimed-at spot, the person stops pushing",
            "push_duration_s": "s of simulated motion per push (a nudge of a few mm)",
            "seed": "seeds the person's imprecision",
            "knocked_m": "m: an object this far from where it was put was knocked away; no correction",
        },
    )
    calibration: str = setting("", "grasp-rule YAML; empty = the calibration.yaml shipped with the service")
    knowledge: str = setting(
        "",
        "the person's measured success regions (JSON); empty = the knowledge.json shipped with the service; "
        "'none' = the grasp rules alone",
    )


def robot_gone(key: AnyKey, error: CallFailed) -> RpcError:
    """The answer when the robot's keys are silent: not_ready, so the coordinator waits for it and redoes
    the trial."""
    return RpcError(NOT_READY, f"{key.path}: {error}")


class BusArm:
    """The caregiver's Arm over the robot's keys: world/truth, icub/right_arm/reach, the arm state.

    It reaches for one owner at a time (:meth:`acting_for`): the caller of the correction it serves.
    """

    def __init__(self, bus: Bus) -> None:
        self.bus = bus
        self.icub: IcubClient | None = None  # the reaching client of the correction being served
        self.world = WorldClient(bus, robot_gone)
        self.state: Latest[m.ArmState] = IcubClient(bus, robot_gone, keep_lease=False).arm_state()

    def acting_for(self, owner: str) -> BusArm:
        """Reach from now on as ``owner`` (the caller's lease covers the pushes); no keeper: the caller keeps it."""
        if not owner.strip():
            raise RpcError(
                BAD_REQUEST,
                "caregiver/correct moves the arm for its caller: name the caller's arm owner id (the one its "
                "own motions carry), so the correction runs under the caller's lease",
                "owner",
            )
        self.icub = IcubClient(self.bus, robot_gone, owner=owner, keep_lease=False)
        return self

    def truth(self) -> m.WorldTruth:
        return self.world.truth()

    def palm_estimate(self) -> np.ndarray:
        state = self.state.wait_for(lambda s: not s.moving, 2.0)
        if state is None:
            raise RpcError(NOT_READY, f"no (still) arm state on {keys.ARM_STATE.path} within 2 s")
        return np.array(state.palm_position, dtype=float)

    def reach(self, target: np.ndarray, style: GraspStyle, duration_s: float) -> m.ReachReply:
        if self.icub is None:
            raise RpcError(NOT_READY, "no owner to reach for: acting_for(owner) first")
        return self.icub.reach(target, style, duration_s)

    def shapes(self) -> dict[str, bool]:
        """Which catalog objects have a round footprint (their extents do not turn with yaw)."""
        catalog = self.world.objects()
        return {o.name: has_round_footprint(o.shape, o.size) for o in catalog.objects}


def serve(config: Config, bus: Bus, stopping: threading.Event) -> None:
    """Answer caregiver/correct until ``stopping`` is set."""
    path = Path(config.calibration) if config.calibration else CALIBRATION_FILE
    rules = load_rules(path)
    try:
        knowledge = None if config.knowledge == "none" else load_knowledge(config.knowledge or None)
    except KnowledgeError as error:  # one line in the log and a non-zero exit: no traceback, no token
        log.error("cannot read the person's knowledge: %s", error)
        raise SystemExit(1) from None
    caregiver = Caregiver(rules, config.person, knowledge)
    arm = BusArm(bus)
    log.info("grasp rules from %s for %s; noise %.1f mm", path, ", ".join(rules), 1000 * config.person.noise_m)
    if knowledge is not None:
        log.info(
            "success regions from %s: %s",
            config.knowledge or KNOWLEDGE_FILE,
            "; ".join(f"{style} {len(knowledge.objects(style))} objects" for style in GRASP_STYLES),
        )

    def correct(request: m.CorrectRequest) -> m.CorrectReply:
        acting = arm.acting_for(request.owner)  # before anything: no owner, no correction
        if not caregiver.round_objects:
            caregiver.round_objects = arm.shapes()
        reply = caregiver.correct(acting, request.style, request.attempt, request.placed_position)
        done = caregiver.last
        if done is not None:
            log.info(
                "correction %s attempt %d: %s cm in %d pushes, %.1f mm from the aimed spot%s",
                request.style,
                request.attempt,
                np.round(100 * reply.correction, 2).tolist(),
                done.pushes,
                1000 * done.final_error_m,
                f" (refused: {done.refused})" if done.refused else "",
            )
        return reply

    bus.serve(keys.CAREGIVER_CORRECT, correct)
    stopping.wait()


def main(argv: list[str] | None = None) -> int:
    """``graspling run caregiver-sim``: run the simulated caregiver until SIGINT / SIGTERM."""
    return run_service(SERVICE, Config, serve, argv, description=__doc__ or "")


if __name__ == "__main__":
    raise SystemExit(main())
