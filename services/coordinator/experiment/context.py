"""What every mode of a run works with: :class:`RunContext` — the config, the lab (a pool of robots and
a learner), the journal, the progress sink, the named random streams and what the run has counted.

The modes (``stage1``, ``stage2``, ``testing``, ``evaluation``) are plain functions over one context;
``manager`` builds it and calls them in the thesis' order.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from graspling.services.coordinator.experiment.journal import Journal
from graspling.services.coordinator.experiment.lab import Learner, Robot
from graspling.services.coordinator.experiment.plan import ExperimentConfig, TrialSpec, rng_for
from graspling.services.coordinator.experiment.pool import RobotPool
from graspling.services.coordinator.experiment.trial import Attempt, PerceptionCache, TrialSettings
from graspling.shared.messages import EvaluateReply, TrainReply
from graspling.shared.vocabulary import GraspStyle


class ProgressSink(Protocol):
    """Where the experiment reports what it does (the progress bar and the status publisher)."""

    def set_mode(self, mode: str, style: str) -> None: ...

    def set_phase(self, phase: str, spec: TrialSpec) -> None: ...

    def add_planned(self, count: int) -> None: ...

    def trial_done(self, attempt: Attempt, replayed: bool) -> None: ...

    def evaluated(self, style: str, name: str, reply: EvaluateReply) -> None: ...

    def note(self, text: str) -> None: ...


class NullProgress:
    """A ProgressSink that reports nothing (tests, library use)."""

    def set_mode(self, mode: str, style: str) -> None:
        return None

    def set_phase(self, phase: str, spec: TrialSpec) -> None:
        return None

    def add_planned(self, count: int) -> None:
        return None

    def trial_done(self, attempt: Attempt, replayed: bool) -> None:
        return None

    def evaluated(self, style: str, name: str, reply: EvaluateReply) -> None:
        return None

    def note(self, text: str) -> None:
        return None


@dataclass
class StyleModels:
    """The models trained for one grasp style so far (the learner's replies, with their model ids)."""

    stage1: TrainReply | None = None
    stage2: TrainReply | None = None
    control: TrainReply | None = None


def trial_settings(config: ExperimentConfig) -> TrialSettings:
    """The trial's settings as the experiment's config sets them."""
    return TrialSettings(
        reach_duration_s=config.reach_duration_s,
        lift_height_m=config.lift_height_m,
        lift_duration_s=config.lift_duration_s,
        lift_hold_s=config.lift_hold_s,
        rose_threshold_m=config.rose_threshold_m,
        reuse_perception=config.reuse_perception,
        max_retries=config.max_trial_retries,
        bbox_kind=config.bbox_kind,
    )


@dataclass
class RunContext:
    """One run: what it is given (config, lab, journal, progress) and what it has counted so far.

    The counters are updated from the pool's threads, under ``lock``.
    """

    config: ExperimentConfig
    run_id: str
    pool: RobotPool[Robot]
    learner: Learner
    journal: Journal
    progress: ProgressSink
    settings: TrialSettings
    cache: PerceptionCache
    models: dict[str, StyleModels] = field(default_factory=dict)  # per style, as trained
    retries: int = 0  # attempts redone because a service was lost
    attempts_seen: int = 0  # attempts run or replayed
    perception_failures: list[str] = field(default_factory=list)  # attempts given up: the object was not perceived
    lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    @classmethod
    def create(
        cls,
        config: ExperimentConfig,
        run_id: str,
        robots: Sequence[Robot],
        learner: Learner,
        journal: Journal,
        progress: ProgressSink | None = None,
        settings: TrialSettings | None = None,
        stopping: threading.Event | None = None,
    ) -> RunContext:
        """A fresh run's context; ``stopping``: set it to stop after the trials in progress."""
        settings = settings or trial_settings(config)
        return cls(
            config=config,
            run_id=run_id,
            pool=RobotPool(robots, stopping),
            learner=learner,
            journal=journal,
            progress=progress or NullProgress(),
            settings=settings,
            cache=PerceptionCache(settings.pose_tolerance_m),
        )

    def rng(self, *names: object) -> np.random.Generator:
        """The run's random stream of one named draw (see :func:`plan.rng_for`)."""
        return rng_for(self.config.seed, *names)

    def model_ids(self, style: GraspStyle, *stages: str) -> dict[str, str]:
        """The model ids of ``style``'s trained ``stages``; RuntimeError if one is not trained yet."""
        models = self.models[style]
        ids = {}
        for stage in stages:
            reply = getattr(models, stage)
            if reply is None:
                raise RuntimeError(f"{style} {stage} is not trained yet")
            ids[stage] = reply.model_id
        return ids
