"""`graspling bench soak`: its figure arithmetic, and the short form against a real `graspling up`."""

from __future__ import annotations

import json
import subprocess

import pytest

from graspling.bench.soak import (
    KeyCount,
    figures,
    key_figures,
    restarts_from_events,
    restarts_from_pids,
    rss_figures,
    warmup_seconds,
)
from graspling.shared.services import always_on
from tests.conftest import REPO, graspling_cmd


def test_the_warm_up_is_the_first_minute_or_a_fifth_of_a_short_run() -> None:
    assert warmup_seconds(600) == 60
    assert warmup_seconds(120) == pytest.approx(24)
    assert warmup_seconds(20) == pytest.approx(4)


def test_a_keys_rate_comes_from_the_publishers_stamps_and_its_arrivals_from_the_window() -> None:
    count = KeyCount("icub/right_arm/state", 50.0, samples=101, first_stamp=1000.0, last_stamp=1002.0, lost=3)
    assert key_figures(count, seconds=4.0) == {
        "rate_hz": 50.0,  # 100 intervals in 2 s of stamps
        "arrival_rate_hz": 25.25,  # 101 samples in the 4 s watched
        "declared_hz": 50.0,
        "samples": 101,
        "lost": 3,
        "malformed": 0,
    }
    silent = key_figures(KeyCount("coordinator/status", 1.0), seconds=4.0)
    assert silent["rate_hz"] is None and silent["samples"] == 0 and silent["arrival_rate_hz"] == 0.0


def test_memory_growth_is_from_the_first_sample_after_the_warm_up_to_the_last() -> None:
    samples = [(0.0, 50_000_000), (5.0, 100_000_000), (10.0, 110_000_000), (15.0, 105_000_000)]
    assert rss_figures(samples, warmup_s=4.0) == {
        "rss_warmup_mb": 100.0,  # the sample at 5 s, the first at or after 4 s: the import's 50 MB are not growth
        "rss_end_mb": 105.0,
        "rss_peak_mb": 110.0,
        "growth_pct": 5.0,
    }
    # a run shorter than its warm-up compares the last sample with itself
    assert rss_figures([(0.0, 80_000_000), (1.0, 90_000_000)], warmup_s=4.0)["growth_pct"] == 0.0
    assert rss_figures([], warmup_s=4.0)["growth_pct"] is None


def test_restarts_are_counted_from_ups_events_or_from_new_process_ids() -> None:
    events = [
        {"event": "started", "service": "learner"},
        {"event": "exited", "service": "learner", "code": -9},
        {"event": "restarted", "service": "learner"},
        {"event": "exited", "service": "router", "code": 0},
        {"event": "restarted", "service": "router"},
        {"event": "exited", "service": "learner", "code": -9},
        {"event": "restarted", "service": "learner"},
    ]
    assert restarts_from_events(events) == {"learner": 2, "router": 1}
    assert restarts_from_pids({"learner": [10, 10, 12, 12, 15], "router": [3, 3]}) == {"learner": 2, "router": 0}


def test_the_figures_add_up_the_keys_and_services() -> None:
    counts = [
        KeyCount("a", 10.0, samples=11, first_stamp=0.0, last_stamp=1.0, lost=2, malformed=1),
        KeyCount("b", None),
    ]
    memory = {"icub-sim": [(0.0, 100_000_000), (30.0, 100_000_000), (100.0, 120_000_000)], "router": []}
    result = figures(counts, 100.0, memory, {"icub-sim": 1}, {"ok": 3, "failed": 0})
    assert result["warmup_s"] == 20.0 and result["lost"] == 2 and result["malformed"] == 1 and result["restarts"] == 1
    assert result["services"]["icub-sim"] == {
        "rss_warmup_mb": 100.0,
        "rss_end_mb": 120.0,
        "rss_peak_mb": 120.0,
        "growth_pct": 20.0,
        "restarts": 1,
    }
    assert result["services"]["router"]["restarts"] == 0 and result["keys"]["a"]["rate_hz"] == 10.0


@pytest.mark.system
@pytest.mark.timeout(400)
def test_a_short_soak_of_its_own_stack_prints_the_figures() -> None:
    done = subprocess.run(
        graspling_cmd("bench", "soak", "--seconds", "20", "--sample-s", "2", "--place-every-s", "5", "--json"),
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=380,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    result = json.loads(done.stdout)["figures"]
    assert set(result["services"]) == {entry.name for entry in always_on()} | {"router"}
    for name, service in result["services"].items():
        assert service["rss_end_mb"] > 10 and service["growth_pct"] is not None, name
    arm = result["keys"]["icub/right_arm/state"]
    assert arm["samples"] > 100 and arm["rate_hz"] > 0 and arm["malformed"] == 0
    assert result["keys"]["kinect/points"]["samples"] > 0
    assert result["restarts"] == 0 and result["places"]["ok"] >= 1
