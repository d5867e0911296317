"""deploy/wait-for-services.sh, the experiment container's entrypoint, against a stand-in `graspling`
that lists a fixed set of alive services: it runs the command once all are alive, and gives up in time."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "deploy/wait-for-services.sh"


@pytest.fixture
def fake_graspling(tmp_path: Path) -> Path:
    """A `graspling` on PATH: `bus ls --json` prints the services in $ALIVE; anything else echoes argv."""
    alive_file = tmp_path / "alive.json"
    program = tmp_path / "bin" / "graspling"
    program.parent.mkdir()
    program.write_text(f"""#!{sys.executable}
import sys
if sys.argv[1:3] == ["bus", "ls"]:
    print(open({str(alive_file)!r}).read())
else:
    print("ran:", *sys.argv[1:])
""")
    program.chmod(0o755)
    (tmp_path / "bin" / "python3").symlink_to(sys.executable)
    return tmp_path


def run(
    tmp_path: Path, alive: list[str], wait_for: str, timeout: str = "20", run_id: str | None = None
) -> subprocess.CompletedProcess[str]:
    (tmp_path / "alive.json").write_text(json.dumps({"services": [{"service": s} for s in alive]}))
    env = {
        **{k: v for k, v in os.environ.items() if k != "GRASPLING_RUN_ID"},
        "PATH": f"{tmp_path / 'bin'}:{os.environ['PATH']}",
        "GRASPLING_WAIT_FOR": wait_for,
        "GRASPLING_WAIT_TIMEOUT": timeout,
        **({"GRASPLING_RUN_ID": run_id} if run_id is not None else {}),
    }
    return subprocess.run(
        ["sh", str(SCRIPT), "experiment", "--config", "quick"], capture_output=True, text=True, env=env, timeout=60
    )


def test_runs_the_command_once_every_service_is_alive(fake_graspling: Path) -> None:
    result = run(fake_graspling, ["router", "icub-sim", "learner"], "icub-sim,learner")
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "ran: experiment --config quick"


def test_gives_up_naming_what_is_missing(fake_graspling: Path) -> None:
    start = time.monotonic()
    result = run(fake_graspling, ["icub-sim"], "icub-sim,learner,featurizer", timeout="1")
    assert result.returncode == 1
    assert "not alive after 1 s: learner,featurizer" in result.stderr
    assert "ran:" not in result.stdout
    assert time.monotonic() - start < 30


def test_waits_for_nothing_when_nothing_is_named(fake_graspling: Path) -> None:
    result = run(fake_graspling, [], "")
    assert result.returncode == 0
    assert result.stdout.strip() == "ran: experiment --config quick"


def test_a_run_id_names_the_run_folder_under_runs(fake_graspling: Path) -> None:
    result = run(fake_graspling, ["learner"], "learner", run_id="r42")
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "ran: experiment --config quick --out /runs/r42"


def test_an_empty_run_id_leaves_the_experiment_its_fresh_default_folder(fake_graspling: Path) -> None:
    result = run(fake_graspling, ["learner"], "learner", run_id="")
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "ran: experiment --config quick"
