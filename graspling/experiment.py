"""`graspling experiment`: the whole experiment of the thesis, end to end, ending in a report.

    graspling experiment                          # thesis config, both grasp styles
    graspling experiment --config quick --out runs/ci
    graspling experiment --resume runs/<run-id>

A thin entry: the Experiment Manager lives in ``services/coordinator`` (see docs/experiment.md).
"""

from __future__ import annotations

from graspling.services.coordinator.service import main

__all__ = ["main"]
