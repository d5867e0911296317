"""learner over a real zenoh bus, as its own process: the four rpcs, their errors, and SIGKILL safety.

The learner runs as `python -m graspling run learner` (the real command) on an explicit loopback
endpoint, multicast scouting off; the test is a zenoh peer it connects to.
"""

from __future__ import annotations

import signal
import socket
import sqlite3
import subprocess
import sys
import threading
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import zenoh

from graspling.shared import codec, keys
from graspling.shared import messages as m
from graspling.shared.bus import Bus, BusConfig
from graspling.shared.errors import CallFailed, RpcError
from tests.waiting import wait_for_answer

pytestmark = [pytest.mark.timeout(180), pytest.mark.system]


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def start_learner(endpoint: str, store: Path) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "graspling",
            "run",
            "learner",
            "--store",
            str(store),
            "--mode",
            "peer",
            "--connect",
            endpoint,
            "--restarts",
            "0",
            "--log-level",
            "warning",
        ]
    )


def wait_ready(bus: Bus, process: subprocess.Popen[bytes], timeout_s: float = 60.0) -> None:
    """Ready once train answers (a structured not_ready for a run without trials)."""

    def refusal() -> RpcError:
        try:
            bus.call(keys.LEARNER_TRAIN, m.TrainRequest(run_id="nobody", style="side", stage="stage1"), timeout=2.0)
        except RpcError as error:
            return error
        raise AssertionError("train answered for a run without trials")

    error = wait_for_answer(
        refusal, timeout_s, "the learner to answer train", retry_on=(CallFailed,), interval_s=0.2, process=process
    )
    assert error.code == "not_ready"


def stop(process: subprocess.Popen[bytes]) -> int:
    process.send_signal(signal.SIGTERM)
    try:
        return process.wait(timeout=10.0)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait(timeout=5.0)
        return -9


@pytest.fixture
def bus() -> Iterator[tuple[Bus, str]]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    test_bus = Bus.open(BusConfig(mode="peer", connect=[], listen=[endpoint]))
    try:
        yield test_bus, endpoint
    finally:
        test_bus.close()


@pytest.fixture
def learner(bus, tmp_path) -> Iterator[tuple[Bus, subprocess.Popen[bytes]]]:
    test_bus, endpoint = bus
    process = start_learner(endpoint, tmp_path / "run" / "trials.db")
    try:
        wait_ready(test_bus, process)
        yield test_bus, process
        assert process.poll() is None, "the learner died during the test"
    finally:
        code = stop(process)
    assert code == 0


def raw_call(bus: Bus, key: keys.Key, payload: bytes) -> m.ErrorReply:
    """Send bytes the typed call would refuse to send, and return the error reply."""
    for reply in bus.session.get(
        key.under(bus.namespace), payload=payload, timeout=10.0, target=zenoh.QueryTarget.BEST_MATCHING
    ):
        assert reply.err is not None, "expected an error reply"
        return codec.decode(reply.err.payload.to_bytes(), m.ErrorReply)
    raise AssertionError("no reply")


def test_the_four_rpcs_and_their_errors_over_the_bus(learner, world_trials):
    bus, _ = learner
    _, stage1, stage2, _ = world_trials
    acks = [bus.call(keys.LEARNER_TRIALS, record) for record in stage1 + stage2]
    assert [a.trial_id for a in acks] == list(range(1, 81)) and not any(a.duplicate for a in acks)
    assert bus.call(keys.LEARNER_TRIALS, stage1[0]) == m.TrialAck(trial_id=1, duplicate=True)

    trained = {
        stage: bus.call(keys.LEARNER_TRAIN, m.TrainRequest(run_id="run-a", style="side", stage=stage))
        for stage in ("stage1", "stage2", "control")
    }
    assert trained["stage2"].axes[2].features[-1] == "stage1-offset-z"
    request = m.PredictRequest(
        run_id="run-a", style="side", feature_names=list(stage2[0].feature_names), features=stage2[0].features
    )
    predicted = bus.call(keys.LEARNER_PREDICT, request)
    assert predicted.model_ids == {stage: reply.model_id for stage, reply in trained.items()}
    np.testing.assert_allclose(predicted.combined, predicted.stage1 + predicted.correction)
    evaluated = bus.call(
        keys.LEARNER_EVALUATE,
        m.EvaluateRequest(run_id="run-a", style="side", stage="stage1", repeats=10, sweep_thresholds=[0.02]),
    )
    assert evaluated.n_trials == 40 and len(evaluated.sweep) == 1 and evaluated.seconds > 0

    def error(key, message) -> RpcError:
        with pytest.raises(RpcError) as caught:
            bus.call(key, message)
        return caught.value

    wrong_count = replace(request, features=request.features[:-2])
    assert (error(keys.LEARNER_PREDICT, wrong_count).code, "features") == ("bad_request", "features")
    wrong_names = replace(request, feature_names=["?"] + request.feature_names[1:])
    assert error(keys.LEARNER_PREDICT, wrong_names).field == "feature_names"
    unknown = error(keys.LEARNER_PREDICT, replace(request, model_ids={"stage1": "stage1-side-nope"}))
    assert (unknown.code, unknown.field) == ("not_found", "model_ids.stage1")
    too_few = error(keys.LEARNER_TRAIN, m.TrainRequest(run_id="run-b", style="side", stage="stage2"))
    assert too_few.code == "not_ready"
    too_many_folds = error(
        keys.LEARNER_EVALUATE, m.EvaluateRequest(run_id="run-a", style="side", stage="control", folds=50, repeats=2)
    )
    assert (too_many_folds.code, too_many_folds.field) == ("bad_request", "folds")
    # NaN never passes the typed call, so send the bytes by hand: the learner answers, it does not crash
    nan_features = request.features.copy()
    nan_features[0] = np.nan
    reply = raw_call(bus, keys.LEARNER_PREDICT, codec.encode(replace(request, features=nan_features)))
    assert reply.code == "bad_request" and "features" in (reply.field or "")
    reply = raw_call(bus, keys.LEARNER_TRIALS, b"\x93garbage")
    assert reply.code == "bad_request"
    assert bus.call(keys.LEARNER_PREDICT, request).model_ids == predicted.model_ids  # still serving


def test_sigkill_during_a_burst_of_appends_loses_no_acknowledged_trial(bus, tmp_path, world_trials):
    test_bus, endpoint = bus
    _, stage1, stage2, _ = world_trials
    records = [replace(r, run_id="burst", trial_key=f"burst-{i}") for i, r in enumerate((stage1 + stage2) * 3)]
    store = tmp_path / "trials.db"
    process = start_learner(endpoint, store)
    acked: dict[str, int] = {}
    lock = threading.Lock()
    next_record = iter(records)
    enough = threading.Event()

    def appender() -> None:
        while True:
            with lock:
                record = next(next_record, None)
            if record is None:
                return
            try:
                ack = test_bus.call(keys.LEARNER_TRIALS, record, timeout=3.0)
            except (CallFailed, RpcError):
                return  # the learner is gone: this trial is not acknowledged
            with lock:
                acked[record.trial_key] = ack.trial_id
                if len(acked) >= 40:
                    enough.set()

    try:
        wait_ready(test_bus, process)
        threads = [threading.Thread(target=appender, daemon=True) for _ in range(3)]
        for thread in threads:
            thread.start()
        assert enough.wait(timeout=60.0), f"only {len(acked)} appends acknowledged"
        process.send_signal(signal.SIGKILL)  # mid-burst: the appenders are still sending
        process.wait(timeout=10.0)
        for thread in threads:
            thread.join(timeout=15.0)
        with lock:
            acknowledged = dict(acked)
        assert len(acknowledged) < len(records), "the burst was over before the kill"

        process = start_learner(endpoint, store)
        wait_ready(test_bus, process)
        connection = sqlite3.connect(store)
        try:
            assert connection.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
            stored = dict(connection.execute("SELECT trial_key, trial_id FROM trials WHERE run_id = 'burst'"))
        finally:
            connection.close()
        assert {key: stored.get(key) for key in acknowledged} == acknowledged
        # The coordinator retries what it did not see acknowledged: every retry stores once.
        by_key = {r.trial_key: r for r in records}
        for key, trial_id in acknowledged.items():
            assert test_bus.call(keys.LEARNER_TRIALS, by_key[key]) == m.TrialAck(trial_id=trial_id, duplicate=True)
    finally:
        if process.poll() is None:
            assert stop(process) == 0
