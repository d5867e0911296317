"""The trial store: SQLite in WAL mode, one file per run folder, shared by any number of run ids.

Durability. ``append`` returns only after its transaction has committed with ``synchronous=FULL``: in WAL
mode that writes the transaction's frames to the ``-wal`` file and fsyncs it before COMMIT returns. A
process killed with SIGKILL right after cannot lose it — the bytes are in the OS's page cache the moment
``write()`` returns, which ``synchronous=NORMAL`` would already guarantee — and FULL adds the fsync so it
also survives a power cut or a kernel crash. One fsync per trial is cheap at the rate trials arrive (one
every several seconds of robot motion). The service acknowledges a trial only after ``append`` returns.

Schema (version 1, ``PRAGMA user_version``; see docs/learner.md for the column reference):

* ``feature_sets(feature_set_id, names_json)`` — each distinct ordered list of feature names once.
* ``trials`` — one row per stored attempt; ``UNIQUE(run_id, trial_key)`` makes a retried append store
  once: the first committed record of a key wins and a repeat returns its id with ``duplicate = True``.
* ``models(model_id, run_id, style, stage, generation, trained_at, n_trials, spec_json)`` — trained models
  as JSON data (never pickles); ``generation`` orders them, the newest per (run, style, stage) is current.

An existing file is looked at before it is opened for writing: an empty, cut-short or garbled file, or an
SQLite file that is not a trial store, is a :class:`StoreError` naming the file and what is wrong, and
the file is left byte for byte as it was (opening it as usual would write a fresh schema into an empty
file, or switch a stranger's database to WAL).
"""

from __future__ import annotations

import json
import sqlite3
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, cast

import numpy as np

from graspling.shared.messages.learner import TrialRecord
from graspling.shared.sqlite_files import read_only, sqlite_damage
from graspling.shared.vocabulary import GraspStyle, TrialPhase

SCHEMA_VERSION = 1

_SCHEMA = """
CREATE TABLE feature_sets (
    feature_set_id INTEGER PRIMARY KEY,
    names_json     TEXT NOT NULL UNIQUE              -- JSON list of feature names, in value order
);
CREATE TABLE trials (
    trial_id          INTEGER PRIMARY KEY AUTOINCREMENT,
    run_id            TEXT NOT NULL,
    trial_key         TEXT NOT NULL,                 -- the caller's idempotency key
    stage             TEXT NOT NULL CHECK (stage IN ('stage1', 'stage2', 'test')),
    condition         TEXT NOT NULL,                 -- what produced the offsets
    style             TEXT NOT NULL CHECK (style IN ('side', 'top')),
    object            TEXT NOT NULL,
    object_set        TEXT NOT NULL CHECK (object_set IN ('training', 'novel')),
    pose_x REAL NOT NULL, pose_y REAL NOT NULL, pose_yaw REAL NOT NULL,   -- m, m, rad
    feature_set_id    INTEGER NOT NULL REFERENCES feature_sets (feature_set_id),
    features_json     TEXT NOT NULL,                 -- JSON list of values, same order as the names
    offset_x REAL NOT NULL, offset_y REAL NOT NULL, offset_z REAL NOT NULL,          -- m
    stage1_x REAL, stage1_y REAL, stage1_z REAL,     -- m, the stage-1 prediction (NULL if none)
    correction_x REAL, correction_y REAL, correction_z REAL,  -- m, the caregiver's push (NULL if none)
    tactile_success   INTEGER NOT NULL CHECK (tactile_success IN (0, 1)),
    true_success      INTEGER CHECK (true_success IN (0, 1)),  -- NULL on hardware
    tactile_json      TEXT NOT NULL,                 -- JSON object: the tactile summary
    started_at REAL NOT NULL, finished_at REAL NOT NULL,       -- s, wall clock, the caller's
    stored_at  REAL NOT NULL,                        -- s, wall clock, when the learner committed it
    UNIQUE (run_id, trial_key)
);
CREATE INDEX trials_by_run ON trials (run_id, style, stage);
CREATE TABLE models (
    model_id    TEXT PRIMARY KEY,
    run_id      TEXT NOT NULL,
    style       TEXT NOT NULL,
    stage       TEXT NOT NULL CHECK (stage IN ('stage1', 'stage2', 'control')),
    generation  INTEGER NOT NULL,                    -- increases with every store; the newest is current
    trained_at  REAL NOT NULL,
    n_trials    INTEGER NOT NULL,
    spec_json   TEXT NOT NULL                        -- the model as data (models.OffsetModel.to_dict)
);
CREATE INDEX models_by_run ON models (run_id, style, stage, generation);
"""


class StoreError(Exception):
    """The store file cannot be used (damaged, unknown schema version, not a graspling store).

    The message is one line naming the file and what is wrong with it.
    """

    error_code = "bad_file"


def _damage(path: Path) -> str | None:
    """What is wrong with an existing store file, read without writing a byte; None if it looks whole:
    what :func:`sqlite_damage` finds, or a database of another schema."""
    problem = sqlite_damage(path)
    if problem is not None:
        return problem
    try:
        database = read_only(path)
        try:
            version = database.execute("PRAGMA user_version").fetchone()[0]
            tables = database.execute("SELECT count(*) FROM sqlite_master WHERE type='table'").fetchone()[0]
        finally:
            database.close()
    except sqlite3.DatabaseError as error:
        return f"damaged ({error})"
    if version > SCHEMA_VERSION:
        return f"schema version {version}; this learner knows {SCHEMA_VERSION}"
    if version != SCHEMA_VERSION and tables:
        return f"not a graspling trial store (user_version {version}, {tables} tables)"
    return None


@dataclass(frozen=True)
class StoredModel:
    model_id: str
    run_id: str
    style: str
    stage: str
    generation: int
    trained_at: float
    n_trials: int
    spec_json: str


class TrialStore:
    """Trials and models of one or more runs in one SQLite file; safe to call from several threads."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.path.exists() and (problem := _damage(self.path)) is not None:
            raise StoreError(f"{self.path}: {problem}; the file is left as it is")
        # One connection, serialised by a lock: the learner's rpcs run on separate threads, and SQLite
        # allows one writer anyway. isolation_level=None: transactions are opened explicitly below.
        self._connection = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None, timeout=10.0)
        self._lock = threading.Lock()
        try:
            self._connection.execute("PRAGMA journal_mode=WAL")
            self._connection.execute("PRAGMA synchronous=FULL")
            self._connection.execute("PRAGMA foreign_keys=ON")
            self._migrate()
        except BaseException:
            self._connection.close()
            raise

    # ------------------------------------------------------------------------------ life cycle

    def close(self) -> None:
        """Close the database (idempotent)."""
        with self._lock, suppress(sqlite3.ProgrammingError):
            self._connection.close()

    def __enter__(self) -> TrialStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _migrate(self) -> None:
        version = self._connection.execute("PRAGMA user_version").fetchone()[0]
        if version == SCHEMA_VERSION:
            return
        if version > SCHEMA_VERSION:
            raise StoreError(f"{self.path} has schema version {version}; this learner knows {SCHEMA_VERSION}")
        tables = self._connection.execute("SELECT count(*) FROM sqlite_master WHERE type='table'").fetchone()
        if version == 0 and tables[0] == 0:
            with self._transaction():
                self._connection.executescript("BEGIN IMMEDIATE;" + _SCHEMA + f"PRAGMA user_version={SCHEMA_VERSION};")
            return
        raise StoreError(f"{self.path} is not a graspling trial store (user_version {version})")

    @contextmanager
    def _transaction(self) -> Iterator[sqlite3.Connection]:
        """One write transaction (BEGIN IMMEDIATE takes the write lock at once), committed or rolled back."""
        connection = self._connection
        try:
            yield connection
            if connection.in_transaction:
                connection.execute("COMMIT")
        except BaseException:
            if connection.in_transaction:
                connection.execute("ROLLBACK")
            raise

    # ------------------------------------------------------------------------------------ trials

    def append(self, record: TrialRecord) -> tuple[int, bool]:
        """Store one trial and commit it; returns (trial id, duplicate).

        A record whose (run_id, trial_key) is already stored is not stored again: the stored trial's id is
        returned with ``duplicate = True``.
        """
        names_json = json.dumps(list(record.feature_names))
        values = [float(v) for v in np.asarray(record.features, dtype=np.float64)]
        with self._lock, self._transaction() as db:
            db.execute("BEGIN IMMEDIATE")
            existing = db.execute(
                "SELECT trial_id FROM trials WHERE run_id = ? AND trial_key = ?", (record.run_id, record.trial_key)
            ).fetchone()
            if existing is not None:
                return int(existing[0]), True
            db.execute("INSERT OR IGNORE INTO feature_sets (names_json) VALUES (?)", (names_json,))
            feature_set = db.execute(
                "SELECT feature_set_id FROM feature_sets WHERE names_json = ?", (names_json,)
            ).fetchone()[0]
            cursor = db.execute(
                "INSERT INTO trials (run_id, trial_key, stage, condition, style, object, object_set,"
                " pose_x, pose_y, pose_yaw, feature_set_id, features_json, offset_x, offset_y, offset_z,"
                " stage1_x, stage1_y, stage1_z, correction_x, correction_y, correction_z,"
                " tactile_success, true_success, tactile_json, started_at, finished_at, stored_at)"
                " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    record.run_id,
                    record.trial_key,
                    record.stage,
                    record.condition,
                    record.style,
                    record.object,
                    record.object_set,
                    *_floats(record.pose),
                    feature_set,
                    json.dumps(values),
                    *_floats(record.offset),
                    *_optional_floats(record.stage1_prediction),
                    *_optional_floats(record.correction),
                    int(record.tactile_success),
                    None if record.true_success is None else int(record.true_success),
                    json.dumps({k: float(v) for k, v in record.tactile_summary.items()}),
                    float(record.started_at),
                    float(record.finished_at),
                    time.time(),
                ),
            )
            trial_id = int(cursor.lastrowid or 0)
        return trial_id, False

    def trials(self, run_id: str, style: str | None = None, stage: str | None = None) -> list[tuple[int, TrialRecord]]:
        """The stored trials of a run (optionally one style / stage), oldest first, as (id, record)."""
        query = "SELECT t.*, f.names_json FROM trials t JOIN feature_sets f USING (feature_set_id) WHERE t.run_id = ?"
        parameters: list[object] = [run_id]
        if style is not None:
            query += " AND t.style = ?"
            parameters.append(style)
        if stage is not None:
            query += " AND t.stage = ?"
            parameters.append(stage)
        query += " ORDER BY t.trial_id"
        with self._lock:
            cursor = self._connection.execute(query, parameters)
            columns = [c[0] for c in cursor.description]
            rows = [dict(zip(columns, row, strict=True)) for row in cursor.fetchall()]
        return [(int(row["trial_id"]), _record(row)) for row in rows]

    def trial_count(self, run_id: str | None = None) -> int:
        """How many trials are stored (for one run, or in all)."""
        with self._lock:
            if run_id is None:
                return int(self._connection.execute("SELECT count(*) FROM trials").fetchone()[0])
            return int(
                self._connection.execute("SELECT count(*) FROM trials WHERE run_id = ?", (run_id,)).fetchone()[0]
            )

    def trial_keys(self, run_id: str) -> set[str]:
        """Every stored trial_key of a run."""
        with self._lock:
            rows = self._connection.execute("SELECT trial_key FROM trials WHERE run_id = ?", (run_id,))
            return {row[0] for row in rows.fetchall()}

    def feature_names(self, run_id: str, style: str) -> list[str] | None:
        """The feature names of a run's first trial of a style, or None if it has none yet."""
        with self._lock:
            row = self._connection.execute(
                "SELECT f.names_json FROM trials t JOIN feature_sets f USING (feature_set_id)"
                " WHERE t.run_id = ? AND t.style = ? ORDER BY t.trial_id LIMIT 1",
                (run_id, style),
            ).fetchone()
        return None if row is None else list(json.loads(row[0]))

    # ------------------------------------------------------------------------------------ models

    def save_model(
        self, model_id: str, run_id: str, style: str, stage: str, n_trials: int, spec_json: str
    ) -> StoredModel:
        """Store a model (or mark an identical, already stored one as the newest) and commit."""
        with self._lock, self._transaction() as db:
            db.execute("BEGIN IMMEDIATE")
            generation = int(db.execute("SELECT coalesce(max(generation), 0) + 1 FROM models").fetchone()[0])
            trained_at = time.time()
            db.execute(
                "INSERT INTO models (model_id, run_id, style, stage, generation, trained_at, n_trials,"
                " spec_json) VALUES (?, ?, ?, ?, ?, ?, ?, ?) ON CONFLICT (model_id) DO UPDATE SET"
                " generation = excluded.generation, trained_at = excluded.trained_at",
                (model_id, run_id, style, stage, generation, trained_at, n_trials, spec_json),
            )
        return StoredModel(model_id, run_id, style, stage, generation, trained_at, n_trials, spec_json)

    def model(self, model_id: str) -> StoredModel | None:
        """A stored model by id, or None."""
        with self._lock:
            row = self._connection.execute(
                "SELECT model_id, run_id, style, stage, generation, trained_at, n_trials, spec_json"
                " FROM models WHERE model_id = ?",
                (model_id,),
            ).fetchone()
        return None if row is None else StoredModel(*row)

    def latest_model_id(self, run_id: str, style: str, stage: str) -> str | None:
        """The id of the newest model of a run, style and stage, or None."""
        with self._lock:
            row = self._connection.execute(
                "SELECT model_id FROM models WHERE run_id = ? AND style = ? AND stage = ?"
                " ORDER BY generation DESC LIMIT 1",
                (run_id, style, stage),
            ).fetchone()
        return None if row is None else str(row[0])


def _floats(values: np.ndarray) -> tuple[float, ...]:
    return tuple(float(v) for v in np.asarray(values, dtype=np.float64))


def _optional_floats(values: np.ndarray | None) -> tuple[float | None, ...]:
    return (None, None, None) if values is None else _floats(values)


def _vector(row: dict[str, object], prefix: str) -> np.ndarray | None:
    values = [row[f"{prefix}_{axis}"] for axis in "xyz"]
    if any(v is None for v in values):
        return None
    return np.array(values, dtype=np.float64)


def _record(row: dict[str, object]) -> TrialRecord:
    """Rebuild the TrialRecord a row was stored from.

    The casts are the table's own checks, which the type checker cannot see: CHECK constraints hold stage,
    style and object_set to TrialRecord's literals, and started_at, finished_at are REAL NOT NULL.
    """
    true_success = row["true_success"]
    offset = _vector(row, "offset")
    assert offset is not None
    return TrialRecord(
        run_id=str(row["run_id"]),
        trial_key=str(row["trial_key"]),
        stage=cast(TrialPhase, row["stage"]),
        condition=str(row["condition"]),
        style=cast(GraspStyle, row["style"]),
        object=str(row["object"]),
        object_set=cast(Literal["training", "novel"], row["object_set"]),
        feature_names=list(json.loads(str(row["names_json"]))),
        tactile_success=bool(row["tactile_success"]),
        true_success=None if true_success is None else bool(true_success),
        pose=np.array([row["pose_x"], row["pose_y"], row["pose_yaw"]], dtype=np.float64),
        features=np.array(json.loads(str(row["features_json"])), dtype=np.float64),
        offset=offset,
        stage1_prediction=_vector(row, "stage1"),
        correction=_vector(row, "correction"),
        tactile_summary={k: float(v) for k, v in json.loads(str(row["tactile_json"])).items()},
        started_at=float(cast(float, row["started_at"])),
        finished_at=float(cast(float, row["finished_at"])),
    )
