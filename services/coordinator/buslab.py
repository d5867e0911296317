"""The Robot and Learner of :mod:`.lab` over the bus — and, where a simulated key is absent, a person.

``BusRobot`` calls the keys of one robot namespace through the typed clients of
:mod:`graspling.shared.clients` (icub, world, featurizer, caregiver); an rpc nothing answered or that
timed out becomes :class:`ServiceLost` naming the key's owner, so the trial flow can
wait for the service's liveliness token and redo the trial. The hardware path: without ``world/*`` a
:class:`TerminalWorld` asks the person at the terminal to place each object; without
``caregiver/correct`` a :class:`TerminalCaregiver` asks them to move the hand, and the correction is
the palm's displacement read from ``icub/right_arm/state``.
"""

from __future__ import annotations

import logging
import math
import socket
import sys
import time
from collections.abc import Callable

import numpy as np

from graspling.services.coordinator.experiment.lab import ROUTER, LabConflict, RouterLost, ServiceLost
from graspling.services.coordinator.supervision.stack import alive_in
from graspling.shared import errors, keys
from graspling.shared import messages as m
from graspling.shared.bus import Bus
from graspling.shared.clients import CaregiverClient, FeaturizerClient, IcubClient, LearnerClient, WorldClient
from graspling.shared.errors import FAILED, NOT_READY, CallFailed, RpcError
from graspling.shared.keys import AnyKey
from graspling.shared.vocabulary import GraspStyle

log = logging.getLogger("graspling.coordinator")
PLACE_TRIES = 3  # world/place refused as "not home": send the arm home and try again, this often in all


def arm_owner(run_id: str) -> str:
    """The coordinator's id on the arm's lease: the run's, so a resumed run (a new process) is the same owner
    and takes over the arm its interrupted session still held, instead of being refused ``busy``."""
    return f"coordinator/{run_id}@{socket.gethostname()}"


def service_lost(key: AnyKey, error: CallFailed) -> ServiceLost:
    """What a client of the experiment raises when nothing answered ``key``: the key's owner is lost, or
    the router, when the session has none left (:class:`RouterLost`)."""
    if isinstance(error, errors.RouterLost):
        return RouterLost(error.endpoint, key.path)
    return ServiceLost(key.owner, key.path, str(error))


def refuse_duplicate(error: errors.DuplicateServer) -> LabConflict:
    """What a client of the experiment raises when two servers answered a key: the experiment stops."""
    return LabConflict(str(error))


def has_router(bus: Bus) -> bool:
    """Whether the bus's session is connected to a router (or, in peer mode, to any peer)."""
    info = bus.session.info
    return bool(list(info.routers_zid()) or list(info.peers_zid()))


def wait_alive(bus: Bus, service: str, timeout_s: float, poll_s: float = 0.3) -> bool:
    """Block until ``service`` has a liveliness token in the bus's namespace (True) or time runs out;
    ``ROUTER``: until the session has its router again. Without a router no token is visible, so a
    wait for a service waits for the router first."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if has_router(bus) and (
            service == ROUTER or any(entry["service"] == service for entry in alive_in(bus, bus.namespace))
        ):
            return True
        time.sleep(poll_s)
    return False


# ------------------------------------------------------------------------------------ the person


Prompt = Callable[[str], str]


def ask_on_stderr(text: str) -> str:
    """``input`` with the question on stderr: stdout stays the command's answer (``--json``'s metrics)."""
    print(text, end="", file=sys.stderr, flush=True)
    return input()


class TerminalWorld:
    """world/* for a real lab: the person places the object where asked and confirms with Enter."""

    def __init__(self, catalog: list[m.CatalogObject], prompt: Prompt = ask_on_stderr) -> None:
        self.objects = catalog
        self.prompt = prompt
        self.placements = 0

    def place(self, obj: str, x: float, y: float, yaw: float) -> m.PlaceReply:
        self.prompt(
            f"\nPlace the {obj} on the table at x = {x:+.3f} m, y = {y:+.3f} m (robot frame), turned "
            f"{math.degrees(yaw):+.0f} deg; clear the table of anything else; then press Enter: "
        )
        self.placements += 1
        # a frame newer than the confirmation: scene counters are the simulator's; a real camera's newest
        # frame after the person stepped back is what shows the placed object
        time.sleep(0.5)
        half = yaw / 2
        return m.PlaceReply(
            scene_seq=0,
            position=np.array([x, y, 0.0]),
            orientation=np.array([0.0, 0.0, math.sin(half), math.cos(half)]),
        )


class TerminalCaregiver:
    """caregiver/correct for a real lab: the person moves the held hand and presses Enter."""

    def __init__(self, palm_now: Callable[[], np.ndarray], prompt: Prompt = ask_on_stderr) -> None:
        self.palm_now = palm_now
        self.prompt = prompt

    def correct(self, style: str, attempt: int, placed_position: np.ndarray | None = None) -> m.CorrectReply:
        """The person moves the hand; or, if the reach knocked the object away, says so (RpcError failed).

        The person sees for themselves where the object went, so ``placed_position`` is not needed.
        """
        before = self.palm_now()
        again = " again" if attempt else ""
        answer = self.prompt(
            f"\nThe hand is held before a {style} grasp. Move it{again} to where the grasp would hold, "
            "let go, then press Enter (or type k and Enter if the reach knocked the object away): "
        )
        if answer.strip().lower().startswith("k"):
            raise RpcError(FAILED, "the person says the reach knocked the object away: place it again")
        after = self.palm_now()
        return m.CorrectReply(correction=after - before, palm_before=before, palm_after=after)


# ------------------------------------------------------------------------------------- the robot


class BusRobot:
    """A Robot over the keys of one namespace (see :mod:`.lab`): the typed clients of icub, world,
    featurizer and caregiver, or the person at the terminal in place of world and caregiver.

    Its motions, and the caregiver's corrections, carry ``owner`` (:func:`arm_owner`; by default this
    process's id): the first takes the arm's lease, a keeper renews it through the pauses between trials
    (training, cross-validation), and :meth:`close` gives the arm up."""

    def __init__(
        self,
        bus: Bus,
        world: TerminalWorld | None = None,
        caregiver: TerminalCaregiver | None = None,
        features_timeout_s: float = 5.0,
        owner: str | None = None,
    ) -> None:
        self.bus = bus
        self.name = bus.namespace
        self.world = world  # None: the world keys answer (simulation)
        self.caregiver = caregiver  # None: caregiver-sim answers
        self.features_timeout_s = features_timeout_s
        self.icub = IcubClient(bus, service_lost, owner=owner)
        self.world_keys = WorldClient(bus, service_lost)
        self.featurizer = FeaturizerClient(bus, service_lost)
        self.caregiver_keys = CaregiverClient(bus, service_lost, owner=self.icub.owner)
        for client in (self.icub, self.world_keys, self.featurizer, self.caregiver_keys):
            client.on_conflict = refuse_duplicate

    def palm_now(self, timeout_s: float = 2.0) -> np.ndarray:
        """The palm position from the newest arm state (the robot's own estimate)."""
        state = self.icub.arm_state().wait_for(lambda s: True, timeout_s)
        if state is None:
            raise ServiceLost(keys.ARM_STATE.owner, keys.ARM_STATE.path, "no arm state")
        return np.array(state.palm_position, dtype=float)

    def catalog(self) -> list[m.CatalogObject]:
        if self.world is not None:
            return list(self.world.objects)
        return list(self.world_keys.objects().objects)

    def place(self, obj: str, x: float, y: float, yaw: float) -> m.PlaceReply:
        if self.world is not None:
            return self.world.place(obj, x, y, yaw)
        for tries_left in reversed(range(PLACE_TRIES)):
            try:
                return self.world_keys.place(obj, x, y, yaw)
            except RpcError as error:
                if error.code != NOT_READY or not tries_left:
                    raise
                # the world places only with the arm home and the hand open (an earlier run may have stopped
                # with the hand up, or a home motion was blocked by the object): send it home, then place
                log.info("%s: world/place refused (%s); sending the arm home first", self.name, error.message)
                self.release()
        raise AssertionError("unreachable")

    def features(self, min_scene_seq: int) -> m.ObjectFeatures:
        return self.featurizer.features(min_scene_seq, self.features_timeout_s)

    def reach(self, target: np.ndarray, style: GraspStyle, duration_s: float) -> m.ReachReply:
        return self.icub.reach(target, style, duration_s)

    def correct(self, style: GraspStyle, attempt: int, placed_position: np.ndarray | None = None) -> m.CorrectReply:
        if self.caregiver is not None:
            return self.caregiver.correct(style, attempt, placed_position)
        return self.caregiver_keys.correct(style, attempt, placed_position)

    def grasp(self) -> m.GraspReply:
        return self.icub.grasp()

    def lift(self, height_m: float, duration_s: float = 1.5, hold_s: float = 1.0) -> m.LiftReply:
        return self.icub.lift(height_m, duration_s, hold_s)

    def truth(self) -> m.WorldTruth | None:
        if self.world is not None:
            return None
        return self.world_keys.truth()

    def release(self) -> None:
        self.icub.open_hand()
        self.icub.home()

    def close(self) -> None:
        """Give the arm's lease up (the experiment is over, or stops): another owner may command it."""
        self.icub.close()

    def wait_for(self, service: str, timeout_s: float) -> bool:
        if service == keys.CAREGIVER_CORRECT.owner and self.caregiver is not None:
            return True
        return wait_alive(self.bus, service, timeout_s)


class BusLearner(LearnerClient):
    """The Learner of :mod:`.lab`: the learner's client, a silent learner raising ServiceLost."""

    def __init__(self, bus: Bus) -> None:
        super().__init__(bus, service_lost)
        self.on_conflict = refuse_duplicate

    def wait_for(self, service: str, timeout_s: float) -> bool:
        return wait_alive(self.bus, service, timeout_s)


def world_present(bus: Bus, timeout_s: float = 3.0, tries: int = 3) -> bool:
    """Whether ``world/objects`` answers in the bus's namespace (simulation) or not (a real lab).

    Asked a few times: a session opened a moment ago may not have learned every route yet.
    """
    world = WorldClient(bus)
    for attempt in range(tries):
        try:
            world.objects(timeout_s)
            return True
        except CallFailed:
            if attempt + 1 < tries:
                time.sleep(1.0)
        except RpcError:
            return True  # it answered, with an error: it exists
    return False
