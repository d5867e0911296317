"""What the person watching sees: a tqdm bar (trials, successes so far, ETA) and ``coordinator/status``.

``ConsoleProgress`` is the experiment's ProgressSink (``context.ProgressSink``). It counts attempts and
successes, keeps the mode, phase and object of the attempt in flight, and hands a
:class:`CoordinatorStatus` snapshot to whoever publishes it (the service publishes one a second). Notes
go above the bar (``tqdm.write``).
"""

from __future__ import annotations

import logging
import sys
import threading
import time
from collections import defaultdict

from tqdm import tqdm

from graspling.services.coordinator.experiment.plan import TrialSpec
from graspling.services.coordinator.experiment.trial import Attempt
from graspling.shared.messages import CoordinatorStatus, CrossValidation, EvaluateReply, Tally


class ConsoleProgress:
    """Progress bar plus the status snapshot; thread-safe (parallel robots report through it)."""

    def __init__(self, run_id: str, enabled: bool = True) -> None:
        self.run_id = run_id
        self.trials = 0
        self.successes = 0
        self.replayed = 0
        self.planned = 0
        self.mode = "starting"
        self.style = ""
        self.phase = ""
        self.object = ""
        self.seq = 0
        # (style, stage, condition, run) -> [attempts, successes]; run "" or a learning-curve point's "curve-N"
        self.tallies: dict[tuple[str, str, str, str], list[int]] = defaultdict(lambda: [0, 0])
        self.evaluations: dict[tuple[str, str], CrossValidation] = {}
        self.mode_seconds: dict[str, float] = defaultdict(float)  # wall time per mode, for the report
        self._mode_started = time.monotonic()
        self._lock = threading.Lock()
        self.bar = tqdm(
            total=0,
            unit="trial",
            file=sys.stderr,
            disable=not enabled,
            dynamic_ncols=True,
            smoothing=0.05,
            bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} trials [{elapsed}<{remaining}{postfix}]",
        )

    def set_mode(self, mode: str, style: str) -> None:
        with self._lock:
            now = time.monotonic()
            self.mode_seconds[f"{self.style}/{self.mode}" if self.style else self.mode] += now - self._mode_started
            self._mode_started = now
            self.mode, self.style = mode, style
            self._postfix()

    def set_phase(self, phase: str, spec: TrialSpec) -> None:
        with self._lock:
            self.phase, self.object = phase, spec.object

    def add_planned(self, count: int) -> None:
        with self._lock:
            self.planned = max(self.trials, self.planned + count)
            self.bar.total = self.planned
            self.bar.refresh()

    def trial_done(self, attempt: Attempt, replayed: bool) -> None:
        with self._lock:
            self.trials += 1
            self.replayed += int(replayed)
            self.successes += int(attempt.success)
            record = attempt.record
            run = record.run_id[len(self.run_id) + 1 :] if record.run_id.startswith(self.run_id + ".") else ""
            tally = self.tallies[(record.style, record.stage, record.condition, run)]
            tally[0] += 1
            tally[1] += int(attempt.success)
            if self.trials > self.planned:
                self.planned = self.trials
                self.bar.total = self.planned
            self.bar.update(1)
            self._postfix()

    def evaluated(self, style: str, name: str, reply: EvaluateReply) -> None:
        """A cross-validation came back (``name``: stage1, two_stage, control; the sweep is not a table)."""
        if reply.axes:
            with self._lock:
                self.evaluations[(style, name)] = CrossValidation(style, name, reply.n_trials, list(reply.axes))

    def note(self, text: str) -> None:
        with self._lock:
            if self.bar.disable:
                logging.getLogger("graspling.coordinator").info("%s", text)
            else:
                self.bar.write(text, file=sys.stderr)

    def _postfix(self) -> None:
        self.bar.set_postfix_str(f"{self.successes} held | {self.style} {self.mode}", refresh=False)

    def status(self) -> CoordinatorStatus:
        """The snapshot ``coordinator/status`` publishes."""
        with self._lock:
            self.seq += 1
            return CoordinatorStatus(
                stamp=time.time(),
                seq=self.seq,
                run_id=self.run_id,
                mode=self.mode,
                phase=self.phase,
                style=self.style,
                object=self.object,
                trials=self.trials,
                successes=self.successes,
                planned=self.planned,
                progress=min(1.0, self.trials / self.planned) if self.planned else 0.0,
                tallies=[Tally(*key, *counts) for key, counts in sorted(self.tallies.items())],
                cross_validation=list(self.evaluations.values()),
            )

    def close(self) -> None:
        self.set_mode("done", self.style)
        self.bar.close()


class LogHandler(logging.Handler):
    """Log records above the bar instead of through it."""

    def __init__(self, progress: ConsoleProgress) -> None:
        super().__init__()
        self.progress = progress

    def emit(self, record: logging.LogRecord) -> None:
        try:
            self.progress.note(self.format(record))
        except Exception:
            self.handleError(record)
