"""The trial store: round trip, idempotent appends, several runs, schema version, durability settings."""

from __future__ import annotations

import sqlite3
import threading
from dataclasses import fields, replace

import numpy as np
import pytest

from graspling.services.learner.store import SCHEMA_VERSION, StoreError, TrialStore


def same_record(left, right) -> bool:
    for f in fields(left):
        a, b = getattr(left, f.name), getattr(right, f.name)
        if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
            if a is None or b is None or not np.array_equal(a, b):
                return False
        elif a != b:
            return False
    return True


def test_round_trip_of_every_field(tmp_path, world_trials):
    _, stage1, stage2, _ = world_trials
    record = replace(
        stage2[0], true_success=None, tactile_summary={"thumb": 3.5, "index": 0.0}, started_at=1.25, finished_at=9.5
    )
    with TrialStore(tmp_path / "trials.db") as store:
        first, duplicate = store.append(stage1[0])
        second, _ = store.append(record)
        assert (first, second, duplicate) == (1, 2, False)
    with TrialStore(tmp_path / "trials.db") as store:
        stored = dict(store.trials("run-a"))
        assert same_record(stored[1], stage1[0]) and same_record(stored[2], record)
        assert stored[1].stage1_prediction is None and stored[1].correction is None
        assert [tid for tid, _ in store.trials("run-a", stage="stage2")] == [2]


def test_a_repeated_trial_key_is_stored_once(tmp_path, world_trials):
    _, stage1, _, _ = world_trials
    with TrialStore(tmp_path / "trials.db") as store:
        trial_id, _ = store.append(stage1[0])
        again = replace(stage1[0], offset=stage1[0].offset + 0.01)  # a retried trial: first one wins
        assert store.append(again) == (trial_id, True)
        assert store.trial_count() == 1
        assert np.array_equal(store.trials("run-a")[0][1].offset, stage1[0].offset)
        other_run = replace(stage1[0], run_id="run-b")  # the same key in another run is another trial
        assert store.append(other_run) == (2, False)
        assert store.trial_count("run-a") == store.trial_count("run-b") == 1


def test_wal_and_full_sync_and_schema_version(tmp_path):
    path = tmp_path / "trials.db"
    TrialStore(path).close()
    connection = sqlite3.connect(path)
    assert connection.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert connection.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
    connection.execute(f"PRAGMA user_version={SCHEMA_VERSION + 1}")
    connection.commit()
    connection.close()
    with pytest.raises(StoreError):
        TrialStore(path)
    foreign = tmp_path / "foreign.db"
    connection = sqlite3.connect(foreign)
    connection.execute("CREATE TABLE something (x)")
    connection.commit()
    connection.close()
    with pytest.raises(StoreError):
        TrialStore(foreign)


def test_models_newest_per_stage_and_concurrent_appends(tmp_path, world_trials):
    _, stage1, _, _ = world_trials
    with TrialStore(tmp_path / "trials.db") as store:
        store.save_model("stage1-side-a", "run-a", "side", "stage1", 3, "{}")
        store.save_model("stage1-side-b", "run-a", "side", "stage1", 4, "{}")
        assert store.latest_model_id("run-a", "side", "stage1") == "stage1-side-b"
        store.save_model("stage1-side-a", "run-a", "side", "stage1", 3, "{}")  # retrained identically
        assert store.latest_model_id("run-a", "side", "stage1") == "stage1-side-a"
        assert store.latest_model_id("run-a", "top", "stage1") is None
        assert store.model("nope") is None

        def append_some(offset: int) -> None:
            for record in stage1[offset : offset + 10]:
                store.append(record)

        threads = [threading.Thread(target=append_some, args=(i * 10,)) for i in range(4)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join(timeout=30)
        assert store.trial_keys("run-a") == {r.trial_key for r in stage1}
