"""A damaged trial store (empty, cut in half, garbled header) is refused in one line and left untouched.

The store and, over a real bus, the learner service: it refuses to start, says why in one line of its
log, exits non-zero, and the file keeps its bytes.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from graspling.services.learner.store import StoreError, TrialStore
from graspling.shared.bus import Bus, BusConfig
from tests.conftest import free_port
from tests.damage import DAMAGES


def damaged_store(tmp_path: Path, trials: list, damage: str) -> Path:
    """A store holding ``trials``, closed cleanly (its WAL folded in), then damaged on disk."""
    path = tmp_path / "trials.db"
    with TrialStore(path) as store:
        for record in trials:
            store.append(record)
    path.write_bytes(DAMAGES[damage][0](path.read_bytes()))
    return path


@pytest.mark.parametrize("damage", sorted(DAMAGES))
def test_a_damaged_store_is_refused_in_one_line_and_left_as_it_was(tmp_path, world_trials, damage) -> None:
    path = damaged_store(tmp_path, world_trials[1][:20], damage)
    before = path.read_bytes()
    with pytest.raises(StoreError) as refused:
        TrialStore(path)
    message = str(refused.value)
    assert "\n" not in message and str(path) in message and DAMAGES[damage][1] in message
    assert path.read_bytes() == before


@pytest.mark.system
@pytest.mark.timeout(120)
@pytest.mark.parametrize("damage", sorted(DAMAGES))
def test_the_learner_refuses_to_start_on_a_damaged_store(tmp_path, world_trials, damage) -> None:
    path = damaged_store(tmp_path, world_trials[1][:20], damage)
    before = path.read_bytes()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    command = [sys.executable, "-m", "graspling", "run", "learner", "--store", str(path)]
    with Bus.open(BusConfig(mode="peer", connect=[], listen=[endpoint])):  # the bus it joins
        out = subprocess.run(
            [*command, "--mode", "peer", "--connect", endpoint], capture_output=True, text=True, timeout=90
        )
    log = out.stdout + out.stderr
    assert out.returncode != 0, log
    assert "Traceback" not in log, log
    refusals = [line for line in log.splitlines() if "cannot open the trial store" in line]
    assert len(refusals) == 1 and str(path) in refusals[0] and DAMAGES[damage][1] in refusals[0], log
    assert path.read_bytes() == before
