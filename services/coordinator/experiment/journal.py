"""The coordinator's journal: what this run did, in its own SQLite file, so it can resume and report.

A trial is journaled *before* it is sent to the learner (state ``pending``) and marked ``acked`` once
the learner acknowledged it. A resumed run re-sends every journaled record with its trial key (the
learner stores a key once), so neither a crash before the ack nor one after it loses or doubles a
trial, and the journal and the learner's store always hold the same attempts. Completed steps
(training, evaluations) are journaled with their reply, so a resumed run does not redo them.

Tables (``coordinator.sqlite`` in the run folder, WAL, ``synchronous=FULL``):

* ``meta(key, value)`` — run id, config name and the config as JSON, the styles, the seed.
* ``trials(seq, trial_key, state, record, extras_json)`` — ``record`` is the TrialRecord as it travels
  on the bus (msgpack, graspling's codec), ``extras_json`` what only the coordinator keeps.
* ``steps(name, schema, payload)`` — a completed step's reply message, codec-encoded.

A journal to resume is looked at before it is opened for writing (:meth:`Journal.open_existing`): an
empty, cut-short or garbled file, or an SQLite file that is not a journal, is a :class:`JournalError`
naming the file and what is wrong, and the file is left byte for byte as it was — opening it as usual
would write a fresh schema into an empty file and hide the loss.
"""

from __future__ import annotations

import json
import sqlite3
import threading
from pathlib import Path
from typing import Any, TypeVar

from graspling.shared import codec
from graspling.shared.messages import TrialRecord
from graspling.shared.sqlite_files import sqlite_damage

T = TypeVar("T", bound=codec.Message)

META_NEEDED = ("run_id", "config", "styles")  # what a resumed run reads back

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS trials (
    seq         INTEGER PRIMARY KEY AUTOINCREMENT,
    trial_key   TEXT NOT NULL UNIQUE,
    state       TEXT NOT NULL CHECK (state IN ('pending', 'acked')),
    trial_id    INTEGER,                  -- the learner's id, once acknowledged
    record      BLOB NOT NULL,            -- codec-encoded TrialRecord
    extras_json TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS steps (name TEXT PRIMARY KEY, schema TEXT NOT NULL, payload BLOB NOT NULL);
"""


class DamagedFile(Exception):
    """A run folder's file that cannot be used: the message names the file and what is wrong with it."""

    error_code = "bad_file"  # what `graspling experiment --json` reports it as


class JournalError(DamagedFile):
    """A journal that cannot be resumed (damaged, or not a journal)."""


class Journal:
    """The run's journal; thread-safe (parallel robots journal their trials through one instance)."""

    @classmethod
    def open_existing(cls, path: Path) -> Journal:
        """The journal of a run to resume; JournalError (the file untouched) if it is damaged or not one."""
        problem = sqlite_damage(path)
        if problem is None:
            try:
                database = sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True)
                try:
                    names = {row[0] for row in database.execute("SELECT key FROM meta")}
                finally:
                    database.close()
            except sqlite3.DatabaseError:
                names = set()
            missing = [name for name in META_NEEDED if name not in names]
            if missing:
                problem = f"not a graspling journal (its meta table lacks {', '.join(missing)})"
        if problem is not None:
            raise JournalError(f"{path}: {problem}; the file is left as it is")
        return cls(path)

    def __init__(self, path: Path) -> None:
        self.path = path
        path.parent.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(path, check_same_thread=False, isolation_level=None)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=FULL")
        self._db.executescript(_SCHEMA)
        self._lock = threading.Lock()

    def close(self) -> None:
        with self._lock:
            self._db.close()

    # ------------------------------------------------------------------------------------------- meta

    def set_meta(self, key: str, value: Any) -> None:
        with self._lock:
            self._db.execute("INSERT OR REPLACE INTO meta VALUES (?, ?)", (key, json.dumps(value)))

    def meta(self, key: str, default: Any = None) -> Any:
        with self._lock:
            row = self._db.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return default if row is None else json.loads(row[0])

    # ----------------------------------------------------------------------------------------- trials

    def add_pending(self, record: TrialRecord, extras: dict[str, Any]) -> bool:
        """Journal a record before sending it; False if its key is already journaled (kept as it was)."""
        with self._lock:
            cursor = self._db.execute(
                "INSERT OR IGNORE INTO trials (trial_key, state, record, extras_json) VALUES (?, 'pending', ?, ?)",
                (record.trial_key, codec.encode(record), json.dumps(extras)),
            )
        return cursor.rowcount == 1

    def mark_acked(self, trial_key: str, trial_id: int) -> None:
        with self._lock:
            self._db.execute(
                "UPDATE trials SET state = 'acked', trial_id = ? WHERE trial_key = ?", (trial_id, trial_key)
            )

    def get(self, trial_key: str) -> tuple[TrialRecord, dict[str, Any], str] | None:
        """(record, extras, state) of a journaled trial, or None."""
        with self._lock:
            row = self._db.execute(
                "SELECT record, extras_json, state FROM trials WHERE trial_key = ?", (trial_key,)
            ).fetchone()
        if row is None:
            return None
        return codec.decode(row[0], TrialRecord), json.loads(row[1]), row[2]

    def trials(self, state: str | None = None) -> list[tuple[TrialRecord, dict[str, Any], str]]:
        """Every journaled trial in journal order (optionally only ``pending`` or ``acked`` ones)."""
        query = "SELECT record, extras_json, state FROM trials"
        args: tuple[str, ...] = ()
        if state is not None:
            query += " WHERE state = ?"
            args = (state,)
        with self._lock:
            rows = self._db.execute(query + " ORDER BY seq", args).fetchall()
        return [(codec.decode(bytes(r[0]), TrialRecord), json.loads(r[1]), r[2]) for r in rows]

    def count(self, state: str | None = None) -> int:
        with self._lock:
            if state is None:
                return int(self._db.execute("SELECT COUNT(*) FROM trials").fetchone()[0])
            return int(self._db.execute("SELECT COUNT(*) FROM trials WHERE state = ?", (state,)).fetchone()[0])

    # ------------------------------------------------------------------------------------------ steps

    def step(self, name: str, message_type: type[T]) -> T | None:
        """A completed step's reply, or None if the step has not completed."""
        with self._lock:
            row = self._db.execute("SELECT payload FROM steps WHERE name = ?", (name,)).fetchone()
        return None if row is None else codec.decode(bytes(row[0]), message_type)

    def set_step(self, name: str, reply: Any) -> None:
        with self._lock:
            self._db.execute(
                "INSERT OR REPLACE INTO steps VALUES (?, ?, ?)", (name, type(reply).SCHEMA, codec.encode(reply))
            )

    def forget_step(self, name: str) -> None:
        with self._lock:
            self._db.execute("DELETE FROM steps WHERE name = ?", (name,))

    def step_names(self) -> list[str]:
        with self._lock:
            return [r[0] for r in self._db.execute("SELECT name FROM steps ORDER BY name")]
