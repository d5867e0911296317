"""The process table: every graspling service, the module that runs it, and whether `up` starts it."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ServiceEntry:
    name: str  # as in `graspling run NAME` and the liveliness token
    module: str  # importable module with main(argv) -> int
    always_on: bool  # started by `graspling up` (the coordinator runs per experiment instead)
    description: str


SERVICES: tuple[ServiceEntry, ...] = (
    ServiceEntry(
        "icub-sim",
        "graspling.services.icub_sim.service",
        True,
        "the iCub, its tactile hand, the table and the objects in PyBullet",
    ),
    ServiceEntry(
        "kinect-sim",
        "graspling.services.kinect_sim.service",
        True,
        "a render-only replica of the world seen by a Kinect-like depth camera",
    ),
    ServiceEntry(
        "featurizer",
        "graspling.services.featurizer.service",
        True,
        "table-top segmentation and the 127 object features",
    ),
    ServiceEntry(
        "learner", "graspling.services.learner.service", True, "the trial store, RReliefF and the per-axis GPRs"
    ),
    ServiceEntry(
        "caregiver-sim",
        "graspling.services.caregiver_sim.service",
        True,
        "a simulated person who corrects the hand before the grasp",
    ),
    ServiceEntry(
        "coordinator",
        "graspling.services.coordinator.service",
        False,
        "the experiment manager: both stages, testing, analysis, the report",
    ),
)


def service(name: str) -> ServiceEntry:
    """The process-table entry of a service; KeyError naming the known ones if there is none."""
    for entry in SERVICES:
        if entry.name == name:
            return entry
    raise KeyError(f"no service {name!r}; known: {', '.join(e.name for e in SERVICES)}")
