"""deploy/start-dockerd.sh --stop against a stand-in engine: a process the test starts, named in the pid file.
The stop sends SIGTERM and waits for the process to end; with nothing to stop it says so and succeeds."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[2] / "deploy/start-dockerd.sh"


def stop(pid_file: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "DOCKERD_PIDFILE": str(pid_file), "DOCKERD_WAIT": "20"}
    return subprocess.run(["bash", str(SCRIPT), "--stop"], capture_output=True, text=True, env=env, timeout=60)


def test_stop_ends_the_engine_named_in_the_pid_file(tmp_path: Path) -> None:
    stand_in = "import time; time.sleep(120)"  # not a wait: a stand-in engine that runs until it is stopped
    engine = subprocess.Popen([sys.executable, "-c", stand_in])
    # Reap it as soon as it ends, as init reaps the real (detached) dockerd: a zombie would still answer kill -0.
    reaper = threading.Thread(target=engine.wait, daemon=True)
    reaper.start()
    try:
        pid_file = tmp_path / "dockerd.pid"
        pid_file.write_text(f"{engine.pid}\n")
        result = stop(pid_file)
        assert result.returncode == 0, result.stderr
        reaper.join(10)
        assert engine.returncode == -15  # SIGTERM, the signal on which dockerd stops its containers
        assert f"dockerd {engine.pid} stopped" in result.stderr
        assert not pid_file.exists()
    finally:
        if engine.poll() is None:
            engine.kill()
            engine.wait(5)


def test_stop_without_a_started_engine_says_so(tmp_path: Path) -> None:
    result = stop(tmp_path / "none.pid")
    assert result.returncode == 0
    assert "no engine started by this script" in result.stderr
