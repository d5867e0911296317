"""Bench of icub-sim: physics steps per second, full trials per second, skin cost per step.

    python -m graspling.bench.icub_sim --seconds 10  # graspling bench sim --json

``steps_per_s``: world steps (robot + table + one object, the arm's and hand's motors on, the hand
holding the object) per wall second; ``trials_per_s``: full trials (place + settle, reach 1.5 s, grasp,
lift 0.10 m in 1 s, 1 s hold, open, home) per wall second; ``skin_ms_per_step``: wall ms to compute one
192-value skin frame from the contacts of a grasp. Medians over repeats, since the machine is shared.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from typing import Any

import numpy as np

from graspling.services.icub_sim.catalog import DEFAULT_CATALOG
from graspling.services.icub_sim.controller import Controller
from graspling.services.icub_sim.trial import FIXED_POSITIONS, run_trial, true_surface_centre
from graspling.services.icub_sim.world import World, WorldConfig
from graspling.shared.catalog import load_catalog
from graspling.shared.vocabulary import GRASP_STYLES
from graspling.tools.reliability import good_offset

BENCH_OBJECT = "soup_can"
BENCH_OFFSETS = {style: good_offset(BENCH_OBJECT, style) for style in GRASP_STYLES}  # good ones (docs)


def _steps_per_s(world: World, seconds: float) -> tuple[list[float], list[float]]:
    """Steps per wall second and per CPU second of this process, in blocks of 240 steps."""
    rates, cpu_rates = [], []
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        started, cpu_started = time.perf_counter(), time.process_time()
        world.step(240)
        rates.append(240 / (time.perf_counter() - started))
        cpu_rates.append(240 / max(time.process_time() - cpu_started, 1e-9))
    return rates, cpu_rates


def _skin_ms(controller: Controller, repeats: int = 200) -> list[float]:
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        controller.skin_frame()
        times.append((time.perf_counter() - started) * 1e3)
    return times


def run_bench(seconds: float = 10.0) -> dict[str, Any]:
    """Run the three measurements within about ``seconds`` of wall time; {"figures": {...}, ...}."""
    catalog = load_catalog(DEFAULT_CATALOG)
    spec = catalog[BENCH_OBJECT]
    world = World(WorldConfig(seed=0))
    try:
        controller = Controller(world)
        # 1. a full trial per style, repeated while the trial budget lasts (about half the time)
        trial_times: list[float] = []
        trial_cpu: list[float] = []
        outcomes = []
        budget = time.monotonic() + seconds * 0.5
        styles = GRASP_STYLES
        index = 0
        while time.monotonic() < budget or len(trial_times) < 2:
            style = styles[index % 2]
            started, cpu_started = time.perf_counter(), time.process_time()
            result = run_trial(world, controller, spec, FIXED_POSITIONS[0], style, BENCH_OFFSETS[style])
            trial_times.append(time.perf_counter() - started)
            trial_cpu.append(time.process_time() - cpu_started)
            outcomes.append(result.held)
            index += 1
        # 2. skin cost with the hand closed on the object (contacts present)
        position, _ = world.place(spec, *FIXED_POSITIONS[0], 0.0)
        controller.reach(true_surface_centre(spec, position, 0.0, "top") + np.array(BENCH_OFFSETS["top"]), "top")
        controller.grasp()
        contacts = len(world.contacts().links)
        skin = _skin_ms(controller)
        # 3. steps per second in that state: robot + table + the object in the hand, motors on
        rates, cpu_rates = _steps_per_s(world, seconds * 0.4)
    finally:
        world.close()
    return {
        "figures": {
            "steps_per_s": round(statistics.median(rates), 1),
            "trials_per_s": round(1.0 / statistics.median(trial_times), 3),
            "skin_ms_per_step": round(statistics.median(skin), 4),
        },
        # per CPU second of this process: what the figures would be on a machine of its own
        "cpu_steps_per_s": round(statistics.median(cpu_rates), 1),
        "cpu_trials_per_s": round(1.0 / statistics.median(trial_cpu), 3),
        "trials": len(trial_times),
        "trial_s_median": round(statistics.median(trial_times), 3),
        "trials_held": int(sum(outcomes)),
        "contacts_during_skin": contacts,
        "object": BENCH_OBJECT,
        "time_step_s": 1.0 / 240.0,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    arguments = parser.parse_args(argv)
    print(json.dumps(run_bench(arguments.seconds), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
