"""Attempts through the journal: run one (or replay it from the journal), journal it, store it, release.

Every attempt goes through the :class:`Journal` first, then the learner; a resumed run replays what is
journaled instead of running it again, and re-sends every journaled record (the learner stores a trial
key once). Calls to a robot or the learner outside a trial wait through a lost service, as trials do.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any, TypeVar

from graspling.services.coordinator.experiment.context import RunContext
from graspling.services.coordinator.experiment.lab import Robot, ServiceLost
from graspling.services.coordinator.experiment.plan import TrialSpec
from graspling.services.coordinator.experiment.trial import (
    Attempt,
    OffsetChoice,
    PerceptionFailed,
    release,
    run_attempt,
)
from graspling.shared.messages import ObjectFeatures, TrialRecord

log = logging.getLogger("graspling.coordinator")
ReplyT = TypeVar("ReplyT")  # what a learner call answers

LEARNER = "learner"

Job = Callable[[Robot], Attempt | None]


def resend_journal(ctx: RunContext) -> None:
    """Send every journaled record to the learner again (its trial key makes this idempotent).

    Pending records were journaled but maybe never acknowledged; acknowledged ones are re-sent too, so
    a learner whose store was replaced still ends up with every trial of the run.
    """
    entries = ctx.journal.trials()
    if not entries:
        return
    resent = 0
    for record, _extras, state in entries:
        ack = append(ctx, record)
        if state == "pending":
            ctx.journal.mark_acked(record.trial_key, ack.trial_id)
            resent += 1
    ctx.progress.note(f"resumed: {len(entries)} journaled trials ({resent} were not yet acknowledged)")


def robot_call(ctx: RunContext, robot: Robot, call: Callable[[Robot], Any]) -> Any:
    """A robot call outside a trial, waited through a lost service like the trials are."""
    settings = ctx.settings
    for retry in range(settings.max_retries + 1):
        try:
            return call(robot)
        except ServiceLost as lost:
            if retry >= settings.max_retries:
                raise
            if not robot.wait_for(lost.service, settings.service_timeout_s):
                raise
    raise AssertionError("unreachable")


def append(ctx: RunContext, record: TrialRecord) -> Any:
    """Store one record in the learner (waiting through a lost learner); the learner's ack."""
    return learner_call(ctx, lambda: ctx.learner.append(record))


def learner_call(ctx: RunContext, call: Callable[[], ReplyT]) -> ReplyT:
    """A learner call, waited through a lost learner up to ``max_retries`` times."""
    settings = ctx.settings
    for retry in range(settings.max_retries + 1):
        try:
            return call()
        except ServiceLost as lost:
            if retry >= settings.max_retries:
                raise
            log.warning("%s; waiting for the learner", lost)
            if not ctx.learner.wait_for(LEARNER, settings.service_timeout_s):
                raise
    raise AssertionError("unreachable")


def journaled_attempt(
    ctx: RunContext,
    robot: Robot,
    spec: TrialSpec,
    choose: Callable[[ObjectFeatures], OffsetChoice],
    correct: bool = False,
) -> Attempt | None:
    """Run (or replay from the journal) one attempt; journal it, store it, release the hand.

    None when the object could not be perceived (after re-placing it): nothing is stored, the
    failure is counted in ``ctx.perception_failures`` and the caller goes on without this attempt.
    """
    known = ctx.journal.get(spec.trial_key)
    if known is not None:
        record, extras, _state = known
        attempt = Attempt(record, extras)
        with ctx.lock:
            ctx.attempts_seen += 1
        ctx.progress.trial_done(attempt, replayed=True)
        return attempt

    def on_retry(_lost: ServiceLost) -> None:
        with ctx.lock:
            ctx.retries += 1

    try:
        attempt = run_attempt(
            robot,
            spec,
            choose,
            ctx.settings,
            ctx.cache,
            correct,
            on_phase=ctx.progress.set_phase,
            on_retry=on_retry,
        )
    except PerceptionFailed as failure:
        with ctx.lock:
            ctx.perception_failures.append(f"{spec.trial_key}: {failure}")
        ctx.progress.note(f"given up on {spec.trial_key}: {failure}")
        release(robot, ctx.settings)
        return None
    ctx.progress.set_phase("store", spec)
    ctx.journal.add_pending(attempt.record, attempt.extras)
    ack = append(ctx, attempt.record)
    ctx.journal.mark_acked(spec.trial_key, ack.trial_id)
    release(robot, ctx.settings)
    with ctx.lock:
        ctx.attempts_seen += 1
    ctx.progress.trial_done(attempt, replayed=False)
    return attempt


def single_job(
    ctx: RunContext, spec: TrialSpec, choose: Callable[[ObjectFeatures], OffsetChoice], correct: bool = False
) -> Job:
    """A pool job of one journaled attempt."""
    return lambda robot: journaled_attempt(ctx, robot, spec, choose, correct)
