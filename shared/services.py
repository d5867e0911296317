"""The process table: every graspling service, the module that runs it, and where it runs.

It is the one list of what runs, read by all three ways of running graspling:

- `graspling up` starts the always-on services (``always_on()``);
- an experiment's stack needs every always-on service, those marked ``per_robot`` once in each robot's
  namespace (``<base>/sim1`` … ``<base>/simN``) and the others once under the base namespace
  (``experiment_services``), and starts the ones it does not find alive;
- compose.yaml has one container per always-on service.

compose.yaml stays hand-written rather than generated from this table: it is the file a deployer reads
and edits (its comments, the YAML anchors, the ports and volumes a deployment chooses), and a generator
would have to carry all of that as data. Instead tests/deploy/test_compose_matches_process_table.py reads
compose.yaml as plain YAML (no Docker needed) and fails when it drifts from this table: a container for
exactly the always-on services, each running `graspling run NAME`, and the experiment waiting for exactly
those.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ServiceEntry:
    """One row of the process table."""

    name: str  # as in `graspling run NAME`, the liveliness token and compose's service name
    module: str  # importable module with main(argv) -> int
    always_on: bool  # started by `graspling up` and compose, needed by every experiment (the coordinator
    # is the experiment itself, run per experiment instead)
    per_robot: bool  # one per robot namespace (it simulates or watches that robot); False: one for the bus
    description: str


SERVICES: tuple[ServiceEntry, ...] = (
    ServiceEntry(
        "icub-sim",
        "graspling.services.icub_sim.service",
        always_on=True,
        per_robot=True,
        description="the iCub, its tactile hand, the table and the objects in PyBullet",
    ),
    ServiceEntry(
        "kinect-sim",
        "graspling.services.kinect_sim.service",
        always_on=True,
        per_robot=True,
        description="a render-only replica of the world seen by a Kinect-like depth camera",
    ),
    ServiceEntry(
        "featurizer",
        "graspling.services.featurizer.service",
        always_on=True,
        per_robot=True,
        description="table-top segmentation and the 127 object features",
    ),
    ServiceEntry(
        "learner",
        "graspling.services.learner.service",
        always_on=True,
        per_robot=False,  # one trial store and one set of models, learning from every robot's trials
        description="the trial store, RReliefF and the per-axis GPRs",
    ),
    ServiceEntry(
        "caregiver-sim",
        "graspling.services.caregiver_sim.service",
        always_on=True,
        per_robot=True,
        description="a simulated person who corrects the hand before the grasp",
    ),
    ServiceEntry(
        "coordinator",
        "graspling.services.coordinator.service",
        always_on=False,
        per_robot=False,
        description="the experiment manager: both stages, testing, analysis, the report",
    ),
)


def service(name: str) -> ServiceEntry:
    """The process-table entry of a service; KeyError naming the known ones if there is none."""
    for entry in SERVICES:
        if entry.name == name:
            return entry
    raise KeyError(f"no service {name!r}; known: {', '.join(e.name for e in SERVICES)}")


def always_on() -> tuple[ServiceEntry, ...]:
    """The services `graspling up` and compose start, in the table's order (the order they are started)."""
    return tuple(entry for entry in SERVICES if entry.always_on)


def experiment_services(per_robot: bool) -> tuple[str, ...]:
    """The names of the services an experiment needs once per robot (``per_robot``) or once for the bus."""
    return tuple(entry.name for entry in always_on() if entry.per_robot == per_robot)
