"""icub-sim on the bus: the simulated iCub right arm, its tactile hand, the table and the objects.

    graspling run icub-sim                        # with the router of `graspling up` on localhost
    python -m graspling.services.icub_sim.service --connect tcp/127.0.0.1:7447 --seed 3 --gui

Publishes ``icub/right_arm/state``, ``icub/torso/state`` and ``icub/skin/right_hand`` (``state_rate_hz``,
wall clock) and
``world/state`` (``world_rate_hz`` and on every scene change); answers the ``icub/*`` behaviours and the
sim-only ``world/*`` keys. Every motion runs under its owner's lease on the arm (``icub/right_arm/lease``,
:mod:`.lease`): another owner's is refused ``busy``, and a lease left ``lease_ttl_s`` without a motion or a
renew puts the arm away (hand open, home). The logic lives in :mod:`.sim` and :mod:`.lease`; this module
only wires them to the bus.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from graspling.services.icub_sim.controller_config import ControllerConfig
from graspling.services.icub_sim.lease import DEFAULT_TTL_S, MAX_TTL_S, ArmLease, LeaseWatchdog
from graspling.services.icub_sim.safety import Refused
from graspling.services.icub_sim.sim import IcubSim
from graspling.services.icub_sim.world import WorldConfig
from graspling.shared import keys
from graspling.shared import messages as m
from graspling.shared.bus import Bus, Publisher
from graspling.shared.config import section, setting
from graspling.shared.errors import RpcError
from graspling.shared.keys import ReplyT, RequestT
from graspling.shared.runner import ServiceConfig, run_service

log = logging.getLogger("graspling.icub_sim")

SERVICE = "icub-sim"


@dataclass
class Config(ServiceConfig):
    """icub-sim's settings: the world (:class:`WorldConfig`), the behaviours, and the publishing rates."""

    world: WorldConfig = section(
        WorldConfig,
        flags={
            "seed": "draws the body-minus-model joint offsets (the lab's kinematic error)",
            "gui": "open a PyBullet window (people watching); headless DIRECT otherwise",
            "joint_offset_std_deg": "deg, std of the seeded joint offsets; unset = iCub's per joint",
            "joint_offset_scale": "x iCub's per-joint spread of the offsets (when joint_offset_std_deg is unset)",
            "joint_offset_max_deg": "deg, the offsets are clipped to this; unset = 2 std per joint",
            "position_loop_error": "x iCub's position-loop steady-state error under gravity (0 = off)",
            "link_compliance_deg_per_nm": "deg / (N m), sag beyond the encoders (no iCub figure: off)",
            "encoder_quantisation": "the encoders read in iCub's steps (12-bit AEA)",
            "table_top_z": "m, table top in the robot frame",
        },
    )
    catalog: str | None = setting(None, "object catalog YAML; the shipped 15 objects when unset")
    state_rate_hz: float = setting(100.0, "Hz, arm state and skin publishing (wall clock; the contract asks >= 50)")
    world_rate_hz: float = setting(40.0, "Hz, world/state publishing (wall clock; the contract asks >= 30)")
    lease_ttl_s: float = setting(
        DEFAULT_TTL_S, "s an owner keeps the arm without a motion or a renew; then the hand opens, the arm goes home"
    )
    lease_max_ttl_s: float = setting(MAX_TTL_S, "s, the longest lease a claim may ask for (a person at a terminal)")
    behaviours: ControllerConfig = section(
        ControllerConfig,
        flags={"wall_timeout_s": "s of wall time after which a motion stops and holds"},
        names={"wall_timeout_s": "motion_timeout_s"},
    )


def build_sim(config: Config) -> IcubSim:
    """The plain-logic simulation the config describes."""
    # scene_seq never goes back, not even across a restart: it starts from the wall clock in ms (a world
    # changes its scene far less often than once a millisecond), so a camera or a caller holding the
    # last run's counter takes the restarted world's scenes as newer, not as stale ones to ignore.
    world = dataclasses.replace(config.world, first_scene_seq=int(time.time() * 1000))
    return IcubSim(world, config.behaviours, config.catalog)


def _guard(handler: Callable[[RequestT], ReplyT]) -> Callable[[RequestT], ReplyT]:
    """Turn the logic's refusals into structured rpc errors."""

    def wrapped(request: RequestT) -> ReplyT:
        try:
            return handler(request)
        except Refused as refusal:
            raise RpcError(refusal.code, str(refusal), refusal.field) from None

    return wrapped


def serve(config: Config, bus: Bus, stopping: threading.Event) -> None:
    """Declare the publishers and servers of icub-sim, publish until ``stopping`` is set."""
    if config.state_rate_hz <= 0 or config.world_rate_hz <= 0:
        raise ValueError("state_rate_hz and world_rate_hz must be positive")
    sim = build_sim(config)
    try:
        arm_publisher = bus.publisher(keys.ARM_STATE)
        torso_publisher = bus.publisher(keys.TORSO_STATE)
        skin_publisher = bus.publisher(keys.SKIN)
        world_publisher = bus.publisher(keys.WORLD_STATE)
        lease = ArmLease(config.lease_ttl_s, config.lease_max_ttl_s)
        bus.serve(keys.ARM_REACH, _guard(lease.leased(sim.reach)))
        bus.serve(keys.HAND_GRASP, _guard(lease.leased(sim.grasp)))
        bus.serve(keys.ARM_LIFT, _guard(lease.leased(sim.lift)))
        bus.serve(keys.HAND_OPEN, _guard(lease.leased(lambda _request: sim.open())))
        bus.serve(keys.ARM_HOME, _guard(lease.leased(lambda _request: sim.home())))
        bus.serve(keys.ARM_LEASE, _guard(lease.answer))
        watchdog = LeaseWatchdog(lease, sim.lock, lambda: _put_away(sim))
        threading.Thread(target=watchdog.run, args=(stopping,), name="lease-watchdog", daemon=True).start()
        bus.serve(keys.WORLD_OBJECTS, _guard(lambda _request: sim.objects()))
        bus.serve(keys.WORLD_PLACE, _guard(sim.place))
        bus.serve(keys.WORLD_GEOMETRY, _guard(lambda _request: sim.geometry()))
        bus.serve(keys.WORLD_TRUTH, _guard(lambda _request: sim.truth()))
        log.info(
            "icub-sim up: %d objects, joint offsets (deg) %s",
            len(sim.catalog),
            [round(float(v), 2) for v in sim.world.joint_offsets * 57.29578],
        )
        _publish(sim, config, arm_publisher, torso_publisher, skin_publisher, world_publisher, stopping)
    finally:
        sim.close()


def _put_away(sim: IcubSim) -> None:
    """What a lapsed lease leaves: the hand open (whatever it held drops) and the arm home."""
    sim.open()
    sim.home()


def _publish(
    sim: IcubSim,
    config: Config,
    arm_publisher: Publisher[m.ArmState],
    torso_publisher: Publisher[m.TorsoState],
    skin_publisher: Publisher[m.SkinFrame],
    world_publisher: Publisher[m.WorldState],
    stopping: threading.Event,
) -> None:
    """Pace the publishers by the wall clock; world/state also goes out at once on a scene change."""
    state_period = 1.0 / config.state_rate_hz
    world_period = 1.0 / config.world_rate_hz
    state_seq = world_seq = 0
    next_state = next_world = time.monotonic()
    last_scene = -1
    while not stopping.is_set():
        now = time.monotonic()
        snapshot = sim.snapshot(max_age_s=state_period / 2)
        if now >= next_state:
            arm_publisher.put(sim.arm_state(snapshot, state_seq))
            torso_publisher.put(sim.torso_state(snapshot, state_seq))
            skin_publisher.put(sim.skin_frame(snapshot, state_seq))
            state_seq += 1
            next_state = max(next_state + state_period, now - state_period)
        if now >= next_world or snapshot.scene_seq != last_scene:
            world_publisher.put(sim.world_state(snapshot, world_seq))
            world_seq += 1
            last_scene = snapshot.scene_seq
            next_world = max(next_world + world_period, now - world_period)
        stopping.wait(max(0.0, min(next_state, next_world) - time.monotonic()))


def main(argv: list[str] | None = None) -> int:
    return run_service(SERVICE, Config, serve, argv, description=__doc__.split("\n\n")[0])


if __name__ == "__main__":
    raise SystemExit(main())
