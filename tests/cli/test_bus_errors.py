"""The bus verbs' failures: one line on stderr, ``{"error": {"code", "message", …}}`` under --json, and
the README's exit codes — 0 a result, 1 no answer or nothing received, 2 an error reply, a usage error or
no bus to ask.

In-process (``graspling.cli.main``) against a real router; one subprocess run checks that no traceback
reaches a terminal.
"""

from __future__ import annotations

import json
import subprocess
import time
from collections.abc import Iterator

import pytest

from graspling.cli import main as graspling
from graspling.shared import keys
from graspling.shared.bus import Bus, BusConfig
from graspling.shared.errors import RpcError
from tests.conftest import free_port, graspling_cmd
from tests.waiting import wait_for_server

pytestmark = pytest.mark.timeout(120)


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, list[str]]:
    """(exit code, stdout, stderr lines) of ``graspling argv`` run in this process."""
    code = graspling(list(argv))
    out, err = capsys.readouterr()
    return code, out, err.strip().splitlines()


def error_of(out: str) -> dict:
    answer = json.loads(out)
    assert set(answer) == {"error"} and {"code", "message"} <= set(answer["error"]), answer
    return answer["error"]


@pytest.fixture
def serving(router_endpoint: str) -> Iterator[str]:
    """A router with a server that answers world/objects with a structured error and world/place slowly."""

    def refuse(_request: object) -> object:
        raise RpcError("busy", "the arm is leased to another owner")

    def dawdle(_request: object) -> object:
        time.sleep(3.0)  # not a wait: a server slower than the caller's timeout, so the caller times out
        raise RpcError("internal", "too late to matter")

    with Bus.open(BusConfig(mode="client", connect=[router_endpoint])) as server:
        server.serve(keys.WORLD_OBJECTS, refuse)
        server.serve(keys.WORLD_PLACE, dawdle)
        wait_for_server(server, keys.WORLD_OBJECTS, 10)
        wait_for_server(server, keys.WORLD_PLACE, 10)
        yield router_endpoint


@pytest.mark.parametrize(
    "verb",
    [("hz", "no/such/key", "--seconds", "0.2"), ("echo", "no/such/key", "--timeout", "0.2"), ("call", "no/such/key")],
    ids=["hz", "echo", "call"],
)
@pytest.mark.parametrize("json_flag", [True, False], ids=["json", "text"])
def test_an_unknown_key_is_one_line_exit_2_and_unknown_key_in_json(router_endpoint, capsys, verb, json_flag) -> None:
    code, out, err = run(capsys, "bus", *verb, "--connect", router_endpoint, *(["--json"] if json_flag else []))
    assert code == 2
    assert len(err) == 1 and "no key 'no/such/key' in the table" in err[0]
    if json_flag:
        error = error_of(out)
        assert error["code"] == "unknown_key" and error["message"] == err[0] and error["key"] == "no/such/key"
    else:
        assert out == ""


def test_a_key_of_the_wrong_kind_is_a_usage_error(router_endpoint, capsys) -> None:
    hz = ("bus", "hz", "world/objects", "--seconds", "0.2")
    code, out, err = run(capsys, *hz, "--json", "--connect", router_endpoint)
    assert code == 2 and error_of(out)["code"] == "wrong_kind" and len(err) == 1
    code, out, err = run(capsys, "bus", "call", "icub/right_arm/state", "--json", "--connect", router_endpoint)
    assert code == 2 and error_of(out)["code"] == "wrong_kind" and len(err) == 1


@pytest.mark.parametrize(
    "verb", [("ls",), ("hz", "icub/right_arm/state"), ("echo", "icub/right_arm/state"), ("call", "world/objects")]
)
def test_no_router_is_no_router_in_json_with_exit_2(capsys, verb) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"  # nothing listens there
    code, out, err = run(capsys, "bus", *verb, "--json", "--connect", endpoint)
    assert code == 2
    error = error_of(out)
    assert error["code"] == "no_router" and endpoint in error["message"] and error["connect"] == endpoint
    assert len(err) == 1 and err[0] == error["message"]


def test_a_call_nothing_answers_exits_1_as_no_answer(router_endpoint, capsys) -> None:
    code, out, err = run(capsys, "bus", "call", "learner/train", "{}", "--json", "--connect", router_endpoint)
    assert code == 1, err
    assert error_of(out)["code"] == "no_answer" and len(err) == 1
    code, out, err = run(capsys, "bus", "call", "learner/train", "{}", "--connect", router_endpoint)
    assert code == 1 and out == "" and len(err) == 1 and "no service answers" in err[0]


def test_a_structured_error_reply_exits_2_with_the_services_code(serving, capsys) -> None:
    code, out, err = run(capsys, "bus", "call", "world/objects", "{}", "--json", "--connect", serving)
    assert code == 2
    error = error_of(out)
    assert error["code"] == "busy" and error["reply"] is True and "leased" in error["message"]
    assert len(err) == 1 and "busy" in err[0]


def test_a_slow_answer_exits_1_as_timeout(serving, capsys) -> None:
    body = '{"object": "soup_can", "x": -0.3, "y": 0.15}'
    code, out, err = run(capsys, "bus", "call", "world/place", body, "--timeout", "0.5", "--json", "--connect", serving)
    assert code == 1 and error_of(out)["code"] == "timeout" and len(err) == 1


def test_a_body_that_is_not_json_is_bad_request_exit_2(serving, capsys) -> None:
    code, out, err = run(capsys, "bus", "call", "world/objects", "{not json", "--json", "--connect", serving)
    assert code == 2 and error_of(out)["code"] == "bad_request" and len(err) == 1


@pytest.mark.parametrize(
    "verb", [("hz", "icub/right_arm/state", "--seconds", "0.3"), ("echo", "icub/right_arm/state", "--timeout", "0.3")]
)
def test_nothing_received_exits_1_as_no_samples(router_endpoint, capsys, verb) -> None:
    code, out, err = run(capsys, "bus", *verb, "--json", "--connect", router_endpoint)
    assert code == 1
    assert error_of(out)["code"] == "no_samples" and len(err) == 1 and "no sample of icub/right_arm/state" in err[0]


def test_a_usage_error_of_a_bus_verb_is_usage_exit_2(capsys) -> None:
    code, out, err = run(capsys, "bus", "hz", "--json")  # no key
    assert code == 2 and error_of(out)["code"] == "usage"


def test_no_traceback_reaches_the_terminal(router_endpoint) -> None:
    done = subprocess.run(
        graspling_cmd("bus", "hz", "no/such/key", "--connect", router_endpoint),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2 and done.stdout == ""
    assert "Traceback" not in done.stderr and len(done.stderr.strip().splitlines()) == 1
