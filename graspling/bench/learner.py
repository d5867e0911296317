"""`graspling bench learner`: how long the thesis' evaluation protocol and one prediction take.

    graspling bench learner --json
    python -m graspling.bench.learner --rounds 3

On a seeded synthetic world (:mod:`graspling.bench.synthetic_trials`): 40 successful stage-1 trials x 127
features, 3 axes.

* ``cv_3fold_500_s`` — ``learner/evaluate`` of stage 1 with the thesis' protocol, 3-fold x 500 repeats
  (4,500 GP fits: RReliefF and the selection inside every fold, hyper-parameters held, see crossval.py),
  including the full-data hyper-parameter fits with restarts; median over ``rounds``.
  ``cv_3fold_500_cpu_s`` is the CPU time of the same: on a shared machine the wall time also holds the
  other processes' turns.
* ``cv_two_stage_3fold_500_s`` / ``cv_control_3fold_500_s`` — the same for the proposed system and the
  control group on 40 stage-2 trials (Tables 7.3 / 7.6).
* ``predict_ms_p50`` / ``predict_ms_p99`` — ``Learner.predict`` with all three families trained (stage 1,
  stage 2 on top of it, control: 9 GPs), request validation and name matching included, no bus.
* ``predict_bus_ms_p50`` — the same call through a zenoh bus (two peers on loopback in this process).

Each figure is measured in this process on the calling machine; the errors (cm) are printed too, next to
the thesis' Table 7.2, as a check that the timed work is the real work.
"""

from __future__ import annotations

import argparse
import json
import socket
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from graspling.bench.synthetic_trials import SyntheticWorld
from graspling.services.learner.crossval import Evaluation, cross_validate
from graspling.services.learner.gpr import one_blas_thread
from graspling.services.learner.learner import Learner, LearnerSettings
from graspling.services.learner.models import SelectionRuleSpec, train_model, training_data
from graspling.services.learner.store import TrialStore
from graspling.shared.messages.learner import EvaluateRequest, PredictRequest, TrainRequest
from graspling.shared.vocabulary import ModelFamily

RUN = "bench"
THESIS_TABLE_7_2_CM = {"x": 0.3754, "y": 0.2582, "z": 0.298}  # side grasp, stage 1, mean error
# The model family each evaluation of the kernel comparison trains, and the evaluation itself.
FAMILY_EVALUATIONS: tuple[tuple[ModelFamily, Evaluation], ...] = (
    ("stage1", "stage1"),
    ("stage2", "two_stage"),
    ("control", "control"),
)


def _evaluate_seconds(learner: Learner, stage: Evaluation, rounds: int) -> tuple[float, float, list[float]]:
    """Median wall and CPU seconds of a 3-fold x 500 evaluation, and its per-axis mean errors (cm)."""
    times, cpu, errors = [], [], []
    for r in range(rounds):
        request = EvaluateRequest(run_id=RUN, style="side", stage=stage, folds=3, repeats=500, seed=r)
        started, started_cpu = time.perf_counter(), time.process_time()
        reply = learner.evaluate(request)
        times.append(time.perf_counter() - started)
        cpu.append(time.process_time() - started_cpu)
        errors = [a.mean_cm for a in reply.axes]
    return statistics.median(times), statistics.median(cpu), errors


def _percentile_ms(samples: list[float], q: float) -> float:
    return float(np.percentile(np.array(samples) * 1000.0, q))


def _bus_predict_ms(learner: Learner, request: PredictRequest, calls: int) -> float | None:
    """p50 of predict through zenoh: the learner's real handler served by one peer, called by another."""
    try:
        from graspling.shared import keys
        from graspling.shared.bus import Bus, BusConfig
    except ImportError:
        return None
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        endpoint = f"tcp/127.0.0.1:{probe.getsockname()[1]}"
    server = Bus.open(BusConfig(mode="peer", connect=[], listen=[endpoint]))
    client = Bus.open(BusConfig(mode="peer", connect=[endpoint], listen=[]))
    try:
        server.serve(keys.LEARNER_PREDICT, learner.predict)
        deadline = time.monotonic() + 10.0
        while True:  # until the peers see each other
            try:
                client.call(keys.LEARNER_PREDICT, request, timeout=1.0)
                break
            except Exception:
                if time.monotonic() > deadline:
                    return None
                time.sleep(0.1)
        samples = []
        for _ in range(calls):
            started = time.perf_counter()
            client.call(keys.LEARNER_PREDICT, request)
            samples.append(time.perf_counter() - started)
        return _percentile_ms(samples, 50)
    finally:
        client.close()
        server.close()


def run_bench(rounds: int = 3, predict_calls: int = 500, seed: int = 0) -> dict[str, Any]:
    """Build the synthetic store, time the protocol and predictions; {"figures": {...}, ...}."""
    world = SyntheticWorld(seed=seed, n_objects=10)
    with tempfile.TemporaryDirectory() as folder, TrialStore(Path(folder) / "trials.db") as store, one_blas_thread():
        learner = Learner(store, LearnerSettings(seed=seed))
        for record in world.stage1_trials(40, run_id=RUN):
            learner.append(record)
        cv_s, cv_cpu_s, stage1_errors = _evaluate_seconds(learner, "stage1", rounds)

        started = time.perf_counter()
        learner.train(TrainRequest(run_id=RUN, style="side", stage="stage1"))
        train_s = time.perf_counter() - started

        def stage1_offsets(features: np.ndarray) -> np.ndarray:
            reply = learner.predict(PredictRequest(run_id=RUN, style="side", feature_names=names, features=features))
            assert reply.stage1 is not None
            return reply.stage1

        names = list(world.stage1_trials(1)[0].feature_names)
        for record in world.stage2_trials(40, stage1_offsets, run_id=RUN):
            learner.append(record)
        two_stage_s, _, two_stage_errors = _evaluate_seconds(learner, "two_stage", 1)
        control_s, _, control_errors = _evaluate_seconds(learner, "control", 1)
        for stage in ("stage2", "control"):
            learner.train(TrainRequest(run_id=RUN, style="side", stage=stage))

        obj = world.objects[0]
        request = PredictRequest(
            run_id=RUN, style="side", feature_names=names, features=world.features(obj, world.random_position())
        )
        for _ in range(20):  # warm the model cache and numpy's code paths
            learner.predict(request)
        samples = []
        for _ in range(predict_calls):
            started = time.perf_counter()
            learner.predict(request)
            samples.append(time.perf_counter() - started)
        bus_ms = _bus_predict_ms(learner, request, min(predict_calls, 300))
        sweep = learner.evaluate(
            EvaluateRequest(
                run_id=RUN, style="side", stage="two_stage", repeats=100, sweep_thresholds=[0.0, 0.02, 0.04, 0.06, 0.08]
            )
        )
    figures: dict[str, Any] = {
        "cv_3fold_500_s": round(cv_s, 3),
        "cv_3fold_500_cpu_s": round(cv_cpu_s, 3),
        "predict_ms_p50": round(_percentile_ms(samples, 50), 3),
        "predict_ms_p99": round(_percentile_ms(samples, 99), 3),
        "cv_two_stage_3fold_500_s": round(two_stage_s, 3),
        "cv_control_3fold_500_s": round(control_s, 3),
        "train_stage1_s": round(train_s, 3),
        "gp_fits_per_cv": 3 * 500 * 3,
    }
    if bus_ms is not None:
        figures["predict_bus_ms_p50"] = round(bus_ms, 3)
    return {
        "figures": figures,
        "trials": 40,
        "features": 127,
        "rounds": rounds,
        "errors_cm": {
            "stage1": dict(zip("xyz", np.round(stage1_errors, 4).tolist(), strict=True)),
            "two_stage": dict(zip("xyz", np.round(two_stage_errors, 4).tolist(), strict=True)),
            "control": dict(zip("xyz", np.round(control_errors, 4).tolist(), strict=True)),
            "thesis_table_7_2_stage1": THESIS_TABLE_7_2_CM,
        },
        "sweep_two_stage_100_repeats": [
            {
                "threshold": p.threshold,
                "mean_cm": round(float(np.mean([a.mean_cm for a in p.axes])), 4),
                "feature_counts": p.feature_counts,
            }
            for p in sweep.sweep
        ],
    }


def kernel_comparison(repeats: int = 5, seed: int = 0) -> dict[str, Any]:
    """Isotropic vs ARD by 3-fold CV with hyper-parameters re-fitted in every fold (docs/learner.md).

    Both kernels see the same folds and the same per-fold selection; errors in cm, mean over axes.
    """
    world = SyntheticWorld(seed=seed, n_objects=10)
    stage1_trials = world.stage1_trials(40, run_id=RUN)
    stage1 = training_data("stage1", list(enumerate(stage1_trials)))
    selection = SelectionRuleSpec("thesis")
    model = train_model(stage1, RUN, "side", selection, seed=seed)
    stage2_trials = world.stage2_trials(40, lambda f: model.predict(f)[0], run_id=RUN)
    trials = list(enumerate(stage1_trials + stage2_trials))
    result: dict[str, Any] = {}
    with one_blas_thread():
        for family, evaluation in FAMILY_EVALUATIONS:
            data = training_data(family, trials)
            row = {}
            for kernel in ("isotropic", "ard"):
                outcome = cross_validate(
                    data,
                    evaluation,
                    selection,
                    repeats=repeats,
                    seed=seed,
                    kernel=kernel,
                    refit_per_fold=True,
                )
                row[kernel] = [round(float(v), 4) for v in outcome.mean_cm]
            result[evaluation] = row
    return result


def main(argv: list[str] | None = None) -> int:
    """Print the benchmark (JSON with --json)."""
    parser = argparse.ArgumentParser(
        prog="graspling bench learner", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--rounds", type=int, default=3, help="timed 3-fold x 500 evaluations (median)")
    parser.add_argument("--predict-calls", type=int, default=500, help="timed predictions")
    parser.add_argument("--seed", type=int, default=0, help="seeds the synthetic world")
    parser.add_argument(
        "--kernels", action="store_true", help="instead: compare isotropic and ARD kernels by CV with per-fold refits"
    )
    args = parser.parse_args(argv)
    if args.kernels:
        print(json.dumps(kernel_comparison(seed=args.seed)))
        return 0
    result = run_bench(args.rounds, args.predict_calls, args.seed)
    if args.json:
        print(json.dumps(result))
    else:
        for name, value in result["figures"].items():
            print(f"{name:28s} {value}")
        print("errors (cm):", json.dumps(result["errors_cm"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
