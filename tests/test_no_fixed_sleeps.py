"""Tests wait on conditions, never on the clock, and skip only where no Docker engine (or, for the view's
browser test, no Chromium) is at hand.

A ``time.sleep`` in a test file is allowed only with a ``# not a wait:`` comment on its line saying
why it is not synchronisation (a publisher's pace, the window a rate is measured over); everything
else waits through ``tests/waiting.py``. A skip must name the missing Docker engine or Chromium: a renamed or
missing module must fail the suite, not hide in a skip. Run: ``pytest -q tests/test_no_fixed_sleeps.py``.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

TESTS = Path(__file__).resolve().parent
THIS_FILE = Path(__file__).resolve()
SLEEP_CALL = re.compile(r"(?<![\w.])(time\.)?sleep\(")
NOT_A_WAIT = "# not a wait:"
SKIP_CALLS = {"skip", "skipif", "importorskip"}
ENGINE_WORDS = ("docker", "engine", "chromium")  # what a machine may lack: an engine, a browser


def checked_files() -> list[Path]:
    return sorted(path for path in TESTS.rglob("*.py") if path.resolve() != THIS_FILE)


def unexplained_sleeps(source: str) -> list[tuple[int, str]]:
    """(line number, line) of each sleep in ``source`` that does not say why it is not a wait."""
    return [
        (number, line.strip())
        for number, line in enumerate(source.splitlines(), start=1)
        if SLEEP_CALL.search(line) and NOT_A_WAIT not in line
    ]


def skips_for_something_else(source: str) -> list[tuple[int, str]]:
    """(line number, code) of each skip in ``source`` — pytest.skip, skipif, importorskip, a bare
    mark.skip — that does not name a missing Docker engine in its call."""
    tree = ast.parse(source)
    calls = [node for node in ast.walk(tree) if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)]
    skip_calls = [call for call in calls if call.func.attr in SKIP_CALLS]  # type: ignore[union-attr]
    found = []
    for call in skip_calls:
        code = ast.get_source_segment(source, call) or ""
        if call.func.attr == "importorskip" or not any(word in code.lower() for word in ENGINE_WORDS):  # type: ignore[union-attr]
            found.append((call.lineno, code.splitlines()[0]))
    called = {id(call.func) for call in skip_calls}
    for node in ast.walk(tree):
        bare = isinstance(node, ast.Attribute) and node.attr == "skip" and id(node) not in called
        if bare and ast.unparse(node.value).endswith("mark"):  # type: ignore[attr-defined]
            found.append((node.lineno, "a mark.skip without a reason"))
    return sorted(found)


def test_no_test_sleeps_to_synchronise() -> None:
    offenders = [
        f"{path.relative_to(TESTS.parent)}:{number}: {line}"
        for path in checked_files()
        for number, line in unexplained_sleeps(path.read_text())
    ]
    assert not offenders, (
        f"wait on the condition (tests/waiting.py), or say on the line why it is '{NOT_A_WAIT} ...':\n"
        + "\n".join(offenders)
    )


def test_tests_skip_only_for_a_missing_docker_engine() -> None:
    offenders = [
        f"{path.relative_to(TESTS.parent)}:{number}: {code}"
        for path in checked_files()
        for number, code in skips_for_something_else(path.read_text())
    ]
    assert not offenders, "a skip hides missing code; only a missing Docker engine or Chromium may skip:\n" + "\n".join(
        offenders
    )


def test_the_checks_catch_what_they_look_for() -> None:
    sample = (
        "import time, pytest\n"
        "time.sleep(0.5)\n"
        "time.sleep(0.5)  # not a wait: a publisher's pace\n"
        "pytest.importorskip('graspling.services.kinect_sim.service')\n"
        "pytest.skip('not written yet')\n"
        "pytest.skip('no Docker engine answers')\n"
        "@pytest.mark.skip\n"
        "def test_x(): pass\n"
        "@pytest.mark.skip(reason='the Docker engine is off')\n"
        "def test_y(): pass\n"
    )
    assert [number for number, _ in unexplained_sleeps(sample)] == [2]
    assert [number for number, _ in skips_for_something_else(sample)] == [4, 5, 7]
