"""`graspling fidelity --quick --json`: the lab measured on coarse grids, end to end, in a subprocess."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path
from typing import Any

import pytest

from graspling.fidelity.lab import OUTCOMES
from graspling.shared.vocabulary import GRASP_STYLES
from tests.conftest import graspling_cmd

pytestmark = [pytest.mark.system, pytest.mark.timeout(600)]


def _run(*args: str, cwd: Path, timeout_s: float = 480) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        graspling_cmd("fidelity", *args),
        capture_output=True,
        text=True,
        timeout=timeout_s,
        cwd=cwd,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    """One `--quick --json --sims 2` run for the module: its folder and what it printed."""
    folder = tmp_path_factory.mktemp("fidelity")
    out = folder / "fidelity"
    done = _run("--quick", "--json", "--sims", "2", "--out", str(out), cwd=folder)
    assert done.returncode == 0, done.stderr[-3000:]
    return out, json.loads(done.stdout)  # JSON alone on stdout, whatever PyBullet printed


def test_fidelity_quick_prints_the_figures_and_writes_the_report(quick_run: tuple[Path, dict[str, Any]]) -> None:
    out, printed = quick_run
    assert list(printed) == ["figures"]
    figures = printed["figures"]
    for key in (
        "workspace_cm2",
        "workspace_x_cm",
        "workspace_y_cm",
        "success_regions",
        "success_fraction",
        "best_offset_sd_cm",
        "perception_error_cm",
        "perception_summary",
        "correction_sd_cm",
        "correction_slope_cm_per_10cm",
        "palm_error_cm",
    ):
        assert key in figures, key

    saved = json.loads((out / "fidelity.json").read_text())
    assert saved["figures"] == figures
    cells = saved["cells"]
    assert len(cells) == 6 * 10  # 8 cm cells over the 48 x 80 cm table
    for cell in cells:
        for style in GRASP_STYLES:
            assert cell["physical"][style]["outcome"] in OUTCOMES
            assert cell["kinematic"][style]["outcome"] in ("ok", "lift_refused", "reach_refused")
            if cell["kinematic"][style]["outcome"] != "ok":  # trials only where the model allows them
                assert cell["physical"][style]["measured"] == "kinematic"
    both = sum(all(cell["physical"][s]["outcome"] == "held" for s in GRASP_STYLES) for cell in cells)
    assert figures["workspace_cm2"] == pytest.approx(both * 8.0 * 8.0)
    assert figures["workspace_cells"] == both
    if both == 0:
        assert figures["workspace_x_cm"] == 0 and figures["workspace_y_cm"] == 0
    else:
        assert figures["workspace_x_cm"] >= 8.0 and figures["workspace_y_cm"] >= 8.0

    # success regions: one object, the two stage-1 positions and one more, three axes, both styles
    assert len(figures["positions"]) == 3
    for style in GRASP_STYLES:
        assert 0.0 <= figures["success_fraction"][style] <= 1.0
        per_position = figures["success_regions"][style]["soup_can"]
        assert len(per_position) == 3
        for per_axis in per_position.values():
            assert set(per_axis) == {"x", "y", "z"}
    scans = saved["scans"]
    assert len(scans) == 2 * 3 * 3 * 3  # styles x positions x axes x (-3, 0, +3 cm)
    assert all(row["outcome"] in OUTCOMES for row in scans)
    assert all(row["success"] == (row["outcome"] == "held") for row in scans)

    frames = figures["perception_error_cm"]["soup_can"]
    assert len(frames) == 3
    for entry in frames.values():
        assert "error" in entry or all(abs(v) < 3.0 for style in GRASP_STYLES for v in entry[style])
    assert figures["palm_error_cm"]["max"] is None or 0.0 < figures["palm_error_cm"]["max"] < 10.0

    markdown = (out / "fidelity.md").read_text()
    assert "workspace_cm2" in markdown and "What cuts the difference" in markdown
    for picture in ("workspace_map.png", "success_regions.png", "palm_error.png"):
        assert (out / picture).stat().st_size > 1000
        assert picture in markdown


def test_the_same_seed_measures_the_same_lab_with_one_robot(
    quick_run: tuple[Path, dict[str, Any]], tmp_path: Path
) -> None:
    out, _ = quick_run
    done = _run("--quick", "--sims", "1", "--no-progress", "--out", str(tmp_path / "one"), cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    two = json.loads((out / "fidelity.json").read_text())
    one = json.loads((tmp_path / "one" / "fidelity.json").read_text())

    def outcomes(saved: dict[str, Any]) -> list[Any]:
        cells = [
            (c["x"], c["y"], s, c["physical"][s]["outcome"], c["physical"][s].get("lift_cm"))
            for c in saved["cells"]
            for s in GRASP_STYLES
        ]
        scans = [
            (r["object"], r["style"], r["position"], r["axis"], r["delta_cm"], r["outcome"], r["lift_cm"])
            for r in saved["scans"]
        ]
        return [cells, scans]

    assert outcomes(one) == outcomes(two)  # each trial depends on its job alone, not on which robot ran it
    assert one["figures"]["success_regions"] == two["figures"]["success_regions"]


def test_fidelity_json_reports_an_error_as_json(tmp_path: Path) -> None:
    done = _run("--quick", "--json", "--object", "no_such_thing", "--out", str(tmp_path / "x"), cwd=tmp_path)
    assert done.returncode != 0
    assert "no_such_thing" in json.loads(done.stdout)["error"]["message"]
