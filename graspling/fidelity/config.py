"""What ``graspling fidelity`` measures and on which grids: one frozen dataclass, and ``--quick``'s grids.

Apart from the measurement so that parsing the command's flags loads no physics.
"""

from __future__ import annotations

from dataclasses import dataclass, replace


@dataclass(frozen=True)
class FidelityConfig:
    """What ``graspling fidelity`` measures and on which grids (units in the comments)."""

    cell_m: float = 0.02  # m, the workspace grid's cell (square), over the whole table
    object: str = "soup_can"  # the workspace map's object, at its good offsets
    objects: tuple[str, ...] | None = None  # success regions and perception; None = the training set
    extra_positions: int = 2  # positions beside the two stage-1 ones, chosen from the held cells
    positions: tuple[tuple[float, float], ...] | None = None  # m, extra positions given instead
    scan_span_m: float = 0.03  # m, each axis is scanned this far either side of the good offset
    scan_step_m: float = 0.01  # m, in steps of this
    lift_m: float = 0.10  # m, the lift the kinematic check plans (the trial lifts 10 cm)
    rose_m: float = 0.03  # m, an object that rose this far really rose (as the reliability table)
    seed: int = 0  # the body: draws the joint offsets every robot of the run shares
    # the workspace map's body: "calibrated" (no calibration offsets, no position-loop shortfall: where the arm
    # physically reaches, grasps and lifts when the hand goes where it is sent; the body's miss is measured
    # apart, as the palm error) or "seed" (the seed's body, which misses by its palm error everywhere)
    workspace_body: str = "calibrated"
    sims: int = 2  # simulated robots (processes) running trials in parallel
    catalog: str | None = None  # the objects' catalog (icub-sim's YAML format); None = icub-sim's own
    # False: no workspace map (the success regions and perception alone, at the stage-1 positions and the
    # given ``positions``): what the caregiver's knowledge of a new catalog needs
    workspace: bool = True

    def scan_deltas(self) -> list[float]:
        """The offsets (m) each axis is scanned at, relative to the good offset."""
        count = int(round(self.scan_span_m / self.scan_step_m))
        return [round(k * self.scan_step_m, 5) for k in range(-count, count + 1)]


# The --quick grids: 8 cm cells, one object, one extra position, 3 cm scan steps (-3, 0, +3 cm)
QUICK = {"cell_m": 0.08, "objects": ("soup_can",), "extra_positions": 1, "scan_step_m": 0.03}


def quick(config: FidelityConfig) -> FidelityConfig:
    """``config`` on the coarse grids of ``--quick``."""
    return replace(config, **QUICK)  # type: ignore[arg-type]
