"""learner on the bus: the trial store, RReliefF and the per-axis GPRs behind four rpcs.

    graspling run learner                                    # with the router of `graspling up`
    graspling run learner --run-dir runs/exp-01              # the store is runs/exp-01/trials.db
    python -m graspling.services.learner.service --store /tmp/trials.db --mode peer --listen tcp/127.0.0.1:7460

Answers ``learner/trials`` (append one trial; the ack is sent only after the commit), ``learner/train``,
``learner/predict`` and ``learner/evaluate``. The logic lives in :mod:`.learner`; this module only opens
the store and binds the logic to its keys. Structured errors (LearnerError) travel as ErrorReply.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass
from pathlib import Path

from graspling.services.learner.gpr import import_sklearn, one_blas_thread
from graspling.services.learner.learner import Learner, LearnerSettings
from graspling.services.learner.models import KernelChoice
from graspling.services.learner.store import StoreError, TrialStore
from graspling.shared import keys
from graspling.shared.bus import Bus
from graspling.shared.config import section, setting
from graspling.shared.runner import ServiceConfig, run_service

log = logging.getLogger("graspling.learner")

SERVICE = "learner"
STORE_NAME = "trials.db"
KERNELS: tuple[KernelChoice, ...] = ("isotropic", "ard", "auto")


@dataclass
class Config(ServiceConfig):
    """The learner's settings: where the store is, and how it fits (:class:`LearnerSettings`)."""

    store: str | None = setting(None, "the SQLite trial store file; overrides run_dir")
    run_dir: str = setting("runs/learner", "the run folder; the store is <run_dir>/trials.db (several runs share it)")
    fitting: LearnerSettings = section(
        LearnerSettings,
        flags={
            "kernel": "isotropic (one length scale, the thesis' form), ard, or auto (CV picks per axis)",
            "restarts": "extra L-BFGS starts per hyper-parameter fit (scikit-learn n_restarts_optimizer)",
            "seed": "seeds the optimiser restarts",
            "n_neighbors": "RReliefF neighbours (the thesis uses 10)",
            "min_train_trials": "fewer successful trials than this: train and evaluate answer not_ready",
            "max_repeats": "evaluate refuses more repeats (a bound on the rpc's time)",
        },
        names={"n_neighbors": "neighbours"},
    )

    def store_path(self) -> Path:
        """Where the trial store lives."""
        return Path(self.store) if self.store else Path(self.run_dir) / STORE_NAME

    def settings(self) -> LearnerSettings:
        """The learner logic's settings; ValueError for values that make no sense."""
        fitting = self.fitting
        if fitting.kernel not in KERNELS:
            raise ValueError(f"kernel must be isotropic, ard or auto, got {fitting.kernel!r}")
        if fitting.restarts < 0 or fitting.n_neighbors < 1 or fitting.min_train_trials < 2:
            raise ValueError("restarts >= 0, neighbours >= 1 and min_train_trials >= 2 are required")
        return fitting


def serve(config: Config, bus: Bus, stopping: threading.Event) -> None:
    """Open the store, answer the four rpcs until ``stopping`` is set, close the store."""
    settings = config.settings()
    path = config.store_path()
    # Tiny matrices: one BLAS thread is faster than two, and leaves the other core to the simulator.
    blas = one_blas_thread()
    try:
        store = TrialStore(path)
    except StoreError as error:  # one line in the log and a non-zero exit: no traceback, no token
        log.error("cannot open the trial store: %s", error)
        blas.restore_original_limits()
        raise SystemExit(1) from None
    with store:
        learner = Learner(store, settings)
        log.info("trial store %s: %d trials", path, store.trial_count())
        bus.serve(keys.LEARNER_TRIALS, learner.append)
        bus.serve(keys.LEARNER_TRAIN, learner.train)
        bus.serve(keys.LEARNER_PREDICT, learner.predict)
        bus.serve(keys.LEARNER_EVALUATE, learner.evaluate)
        # answering (and alive) first; the first train need not wait for scikit-learn's import then
        threading.Thread(target=import_sklearn, name="import-sklearn", daemon=True).start()
        try:
            stopping.wait()
        finally:
            blas.restore_original_limits()
            # The runner closes the servers after serve() returns; an append still in flight then finds
            # the store closed and is answered "internal" (not acked), never half-stored.


def main(argv: list[str] | None = None) -> int:
    """``graspling run learner``: run the learner until SIGINT / SIGTERM."""
    return run_service(SERVICE, Config, serve, argv, description=__doc__ or "")


if __name__ == "__main__":
    raise SystemExit(main())
