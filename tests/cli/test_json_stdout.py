"""`--json` prints JSON alone on stdout: C libraries' output goes to stderr, failures are {"error": {…}}."""

from __future__ import annotations

import ctypes
import json
import os
import subprocess

from graspling.cli import main as graspling
from graspling.json_stdout import json_alone_on_stdout
from tests.conftest import REPO, free_port, graspling_cmd


def _run(*args: str, timeout_s: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run(graspling_cmd(*args), capture_output=True, text=True, cwd=REPO, timeout=timeout_s)


def test_bench_sim_prints_json_alone_though_pybullet_writes_to_descriptor_1():
    done = _run("bench", "sim", "--json", "--seconds", "0.2")
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)  # the whole of stdout: PyBullet's argv[0]= is not in it
    assert result["figures"]["steps_per_s"] > 0
    assert "argv[0]=" in done.stderr  # moved, not lost
    assert "Traceback" not in done.stderr


def test_a_bus_verb_without_a_router_answers_an_error_in_json_and_no_traceback():
    endpoint = f"tcp/127.0.0.1:{free_port()}"  # nothing listens there
    done = _run("bus", "ls", "--json", "--connect", endpoint, timeout_s=60)
    assert done.returncode == 2  # README: the bus could not be opened
    answer = json.loads(done.stdout)
    assert set(answer) == {"error"} and answer["error"]["code"] == "no_router"
    assert "cannot open the bus" in answer["error"]["message"] and endpoint in answer["error"]["message"]
    assert "Traceback" not in done.stderr and "cannot open the bus" in done.stderr


def test_what_c_code_writes_to_descriptor_1_goes_to_stderr_and_print_to_stdout(capfd):
    libc = ctypes.CDLL(None)
    with json_alone_on_stdout() as output:
        os.write(1, b"written to descriptor 1\n")
        libc.printf(b"printf, buffered in C\n")  # flushed before descriptor 1 is stdout again
        print('{"answer": 42}')
    assert output.printed
    libc.fflush(None)
    out, err = capfd.readouterr()
    assert json.loads(out) == {"answer": 42}
    assert "written to descriptor 1" in err and "printf, buffered in C" in err
    # and descriptor 1 is stdout again afterwards
    os.write(1, b"after\n")
    assert capfd.readouterr().out == "after\n"


def test_a_usage_error_under_json_is_an_error_in_json(capsys):
    assert graspling(["bench", "sim", "--json", "--seconds", "soon"]) == 2
    out, err = capsys.readouterr()
    message = "graspling bench sim: error: argument --seconds: invalid float value: 'soon'"
    assert json.loads(out) == {"error": {"code": "usage", "message": message}}
    assert "usage: graspling bench sim" in err


def test_compare_and_experiment_failures_under_json_are_errors_in_json(tmp_path, capsys):
    assert graspling(["compare", str(tmp_path), "--json"]) == 2
    error = json.loads(capsys.readouterr().out)["error"]  # compare's own answer, in the one form
    assert error["code"] == "bad_input" and "no metrics.json" in error["message"]
    assert graspling(["experiment", "--resume", str(tmp_path), "--json"]) == 1
    error = json.loads(capsys.readouterr().out)["error"]
    assert error["code"] == "failed" and "is it a run folder?" in error["message"]


def test_an_unexpected_failure_is_one_line_and_no_traceback(tmp_path, capsys, monkeypatch):
    from graspling.services.coordinator.analysis import compare

    def broken(folders):
        raise RuntimeError("the disk fell off")

    monkeypatch.delenv("GRASPLING_TRACEBACK", raising=False)
    monkeypatch.setattr(compare, "compare", broken)
    assert graspling(["compare", str(tmp_path)]) == 1
    out, err = capsys.readouterr()
    assert (
        out == "" and err == "graspling compare: RuntimeError: the disk fell off (GRASPLING_TRACEBACK=1 shows where)\n"
    )
    assert graspling(["compare", str(tmp_path), "--json"]) == 1
    error = json.loads(capsys.readouterr().out)["error"]
    assert error["code"] == "internal" and "RuntimeError: the disk fell off" in error["message"]
