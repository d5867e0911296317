"""`--resume` on a damaged journal (empty, cut in half, garbled header): one line, the file untouched.

And on a whole journal beside a damaged trial store (the learner `--resume` would start refuses it): the
same one line, at once, rather than the learner's restarts until the stack gives up.
"""

from __future__ import annotations

import json
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest

from graspling.services.coordinator.experiment import plan
from graspling.services.coordinator.experiment.journal import Journal, JournalError
from tests.conftest import free_port
from tests.damage import DAMAGES


def damaged_run(tmp_path: Path, damage: str) -> Path:
    """A run folder whose journal (several pages of meta, closed cleanly) is then damaged on disk."""
    folder = tmp_path / "run"
    journal = Journal(folder / "coordinator.sqlite")
    journal.set_meta("run_id", "run")
    journal.set_meta("config", {"name": "quick", "padding": "x" * 40_000})  # a journal of many pages
    journal.set_meta("styles", ["side"])
    journal.close()
    path = folder / "coordinator.sqlite"
    path.write_bytes(DAMAGES[damage][0](path.read_bytes()))
    return path


@pytest.mark.parametrize("damage", sorted(DAMAGES))
def test_open_existing_names_the_file_and_the_damage_and_writes_nothing(tmp_path, damage) -> None:
    path = damaged_run(tmp_path, damage)
    before = path.read_bytes()
    with pytest.raises(JournalError) as refused:
        Journal.open_existing(path)
    message = str(refused.value)
    assert "\n" not in message and str(path) in message and DAMAGES[damage][1] in message
    assert path.read_bytes() == before


def test_an_sqlite_file_that_is_not_a_journal_is_refused(tmp_path) -> None:
    path = tmp_path / "coordinator.sqlite"
    with sqlite3.connect(path) as other:
        other.execute("CREATE TABLE meta (key TEXT, value TEXT)")
    with pytest.raises(JournalError, match="not a graspling journal"):
        Journal.open_existing(path)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("json_flag", [[], ["--json"]], ids=["text", "json"])
@pytest.mark.parametrize("damage", sorted(DAMAGES))
def test_resume_on_a_damaged_journal_is_one_line_and_the_journal_keeps_its_bytes(tmp_path, damage, json_flag) -> None:
    path = damaged_run(tmp_path, damage)
    before = path.read_bytes()
    out = resume(path.parent, *json_flag)
    assert out.returncode == 1, out.stderr
    assert "Traceback" not in out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0] and DAMAGES[damage][1] in lines[0], out.stderr
    if json_flag:
        error = json.loads(out.stdout)["error"]
        assert error["code"] == "bad_file" and str(path) in error["message"]
    else:
        assert out.stdout == ""
    assert path.read_bytes() == before


def resume(folder: Path, *flags: str) -> subprocess.CompletedProcess[str]:
    nowhere = f"tcp/127.0.0.1:{free_port()}"  # it must say so before it looks for a bus
    return subprocess.run(
        [sys.executable, "-m", "graspling", "experiment", "--resume", str(folder), "--connect", nowhere]
        + ["--no-progress", *flags],
        capture_output=True,
        text=True,
        timeout=90,
    )


@pytest.mark.timeout(120)
@pytest.mark.parametrize("damage", sorted(DAMAGES))
def test_resume_beside_a_damaged_trial_store_names_the_store_at_once(tmp_path, damage) -> None:
    folder = tmp_path / "run"
    journal = Journal(folder / "coordinator.sqlite")
    journal.set_meta("run_id", "run")
    journal.set_meta("config", plan.quick().to_dict())
    journal.set_meta("styles", ["side"])
    journal.close()
    store = folder / "trials.db"
    with sqlite3.connect(store) as database:  # any SQLite file of several pages stands in for the store
        database.execute("CREATE TABLE filler (x BLOB)")
        database.executemany("INSERT INTO filler VALUES (?)", [(b"x" * 1000,)] * 40)
    store.write_bytes(DAMAGES[damage][0](store.read_bytes()))
    before = store.read_bytes()
    out = resume(folder, "--json")
    assert out.returncode == 1, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and str(store) in lines[0] and DAMAGES[damage][1] in lines[0], out.stderr
    assert json.loads(out.stdout)["error"]["code"] == "bad_file"
    assert store.read_bytes() == before
