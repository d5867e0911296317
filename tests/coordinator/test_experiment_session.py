"""`graspling experiment`'s session: exit codes, the journal's entry for it, --json's answer on a stop."""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from graspling.services.coordinator import service
from graspling.services.coordinator.experiment.journal import Journal


@pytest.fixture
def root_logging() -> Iterator[None]:
    """open_run points the root logger at the run folder: give the test run its handlers back."""
    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    try:
        yield
    finally:
        for handler in root.handlers:
            if handler not in handlers:
                handler.close()
        root.handlers[:], root.level = handlers, level


def _session(folder: Path) -> service.RunContext:
    args = service.build_parser().parse_args(["--config", "quick", "--out", str(folder), "--no-progress", "--json"])
    return service.open_run(args, time.monotonic())


@pytest.mark.parametrize(
    ("stop", "code", "ended", "error"),
    [
        (KeyboardInterrupt(), 130, "interrupted", "interrupted"),
        (RuntimeError("robot on fire"), 1, "failed", "RuntimeError: robot on fire"),
    ],
)
def test_a_session_stopped_short_says_how_to_resume_and_is_journaled(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    root_logging: None,
    stop: BaseException,
    code: int,
    ended: str,
    error: str,
) -> None:
    folder = tmp_path / "run"
    run = _session(folder)
    assert (run.run_id, run.styles, run.resumed) == ("run", ("side", "top"), False)
    assert (run.bus_config.mode, run.bus_config.listen) == ("client", [])

    def stopped(*_args: object) -> dict[str, object]:
        raise stop

    monkeypatch.setattr(service, "_run_trials", stopped)
    assert service.run_experiment(run) == code
    answer = json.loads(capsys.readouterr().out)
    assert answer["error"] == {"code": ended, "message": error}
    assert answer["resume"] == f"graspling experiment --resume {folder}"
    journal = Journal(folder / service.JOURNAL_NAME)
    try:
        sessions = journal.meta("sessions")
    finally:
        journal.close()
    assert [entry["ended"] for entry in sessions] == [ended]
    resumed = service.open_run(service.build_parser().parse_args(["--resume", str(folder)]), 0.0)
    resumed.journal.close()
    assert (resumed.resumed, resumed.run_id, resumed.styles) == (True, "run", ("side", "top"))
