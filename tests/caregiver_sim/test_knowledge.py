"""The caregiver who knows each object: the knowledge file (made from a fidelity measurement and from a
small real scan), its interpolation between the scanned positions, and the person aiming by it — with the
grasp rule only as the fallback, said once."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from graspling.services.caregiver_sim.caregiver import Caregiver, CaregiverSettings
from graspling.services.caregiver_sim.rules import load_rules, true_surface_centre
from graspling.shared.caregiver_knowledge import (
    Knowledge,
    KnowledgeError,
    RegionEntry,
    catalog_digest,
    load_knowledge,
    save_knowledge,
)
from graspling.shared.messages import WorldTruth
from graspling.tools.caregiver_knowledge import knowledge_from_regions, scan

CAN = (0.066, 0.066, 0.102)


def entry(x: float, y: float, centre: tuple[float, float, float], name: str = "soup_can") -> RegionEntry:
    return RegionEntry("side", name, CAN, (x, y), centre, (0.02, 0.02, 0.02), (centre[0] + 0.01, centre[1], centre[2]))


def truth_at(x: float, y: float, name: str = "soup_can", size: tuple[float, float, float] = CAN) -> WorldTruth:
    return WorldTruth(
        scene_seq=1,
        object=name,
        object_height_m=0.0,
        joint_offsets=np.zeros(7),
        torso_offsets=np.zeros(3),
        object_position=np.array([x, y, 0.05]),
        object_orientation=np.array([0.0, 0.0, 0.0, 1.0]),
        object_size=np.array(size),
        palm_position=np.array([-0.30, 0.30, 0.10]),
    )


def test_the_centre_is_the_measured_one_at_a_measured_position_and_between_them_a_weighted_mean() -> None:
    knowledge = Knowledge([entry(-0.33, 0.14, (0.04, 0.0, 0.01)), entry(-0.45, -0.03, (0.02, 0.02, -0.01))])
    assert np.allclose(knowledge.palm_offset("side", "soup_can", -0.33, 0.14), [0.04, 0.0, 0.01])
    assert np.allclose(knowledge.palm_offset("side", "soup_can", -0.45, -0.03), [0.02, 0.02, -0.01])
    middle = knowledge.palm_offset("side", "soup_can", -0.39, 0.055)  # as far from both
    assert middle is not None and np.allclose(middle, [0.03, 0.01, 0.0])
    near_first = knowledge.palm_offset("side", "soup_can", -0.35, 0.11)
    assert near_first is not None and 0.03 < near_first[0] < 0.04  # pulled toward the nearer scan
    assert knowledge.label_centre("side", "soup_can", -0.33, 0.14) == pytest.approx([0.05, 0.0, 0.01])


def test_another_size_or_another_style_is_not_the_measured_object() -> None:
    knowledge = Knowledge([entry(-0.33, 0.14, (0.04, 0.0, 0.01))])
    assert knowledge.palm_offset("side", "soup_can", -0.33, 0.14, (0.066, 0.066, 0.20)) is None
    assert knowledge.palm_offset("top", "soup_can", -0.33, 0.14) is None
    assert knowledge.palm_offset("side", "cup", -0.33, 0.14) is None


def test_a_saved_file_loads_back_and_a_damaged_one_is_refused_by_name(tmp_path: Path) -> None:
    knowledge = Knowledge([entry(-0.33, 0.14, (0.04, 0.0, 0.01))], {"made": "today"})
    path = tmp_path / "k.json"
    save_knowledge(knowledge, path)
    again = load_knowledge(path)
    assert again.entries == knowledge.entries and again.about == {"made": "today"}
    data = json.loads(path.read_text())
    data["regions"][0]["true_palm_centre_m"] = [0.0, "nan", 0.0]
    path.write_text(json.dumps(data))
    with pytest.raises(KnowledgeError, match=r"k\.json: region 0"):
        load_knowledge(path)
    path.write_text("{not json")
    with pytest.raises(KnowledgeError, match="not JSON"):
        load_knowledge(path)


def test_the_person_aims_at_this_objects_region_and_falls_back_on_the_rule_once_with_a_warning() -> None:
    rules = load_rules()
    said: list[str] = []
    knowledge = Knowledge([entry(-0.33, 0.14, (0.04, 0.0, 0.01))])
    person = Caregiver(rules, CaregiverSettings(), knowledge, said.append)
    known = truth_at(-0.33, 0.14)
    spot, source = person.spot("side", known)
    assert source == "knowledge"
    assert np.allclose(spot, true_surface_centre(known, "side") + [0.04, 0.0, 0.01])
    other = truth_at(-0.33, 0.14, name="cup", size=(0.072, 0.072, 0.09))
    for _ in range(3):
        spot, source = person.spot("side", other)
    assert source == "rule" and np.allclose(spot, rules["side"].palm_target(other, "side"))
    assert len(said) == 1 and "'cup'" in said[0]


def test_the_knowledge_of_a_fidelity_measurement_keeps_held_centres_and_the_labels_frame() -> None:
    regions = {
        "side": {
            "soup_can": {
                "-0.330,0.140": {
                    axis: {"centre_cm": 3.5, "true_palm_centre_cm": 4.0, "width_cm": 2.0} for axis in "xyz"
                },
                # held nowhere on z: says nothing of where the palm goes
                "-0.390,0.120": {
                    "x": {"centre_cm": 3.5, "true_palm_centre_cm": 4.0, "width_cm": 2.0},
                    "y": {"centre_cm": 0.0, "true_palm_centre_cm": 0.5, "width_cm": 1.0},
                    "z": {"centre_cm": 0.0, "true_palm_centre_cm": None, "width_cm": 0.0},
                },
            }
        }
    }
    perception = [{"object": "soup_can", "position": [-0.33, 0.14], "side": [-1.0, 1.5, 0.5]}]
    knowledge = knowledge_from_regions(regions, perception, {"soup_can": list(CAN)}, {})
    (only,) = knowledge.entries
    assert only.position == (-0.33, 0.14) and only.true_palm_centre_m == pytest.approx((0.04, 0.04, 0.04))
    # a label is an offset from the perceived surface: the commanded centre less the perception's error
    assert only.label_centre_m == pytest.approx((0.045, 0.02, 0.03))


def test_a_small_real_scan_makes_knowledge_of_the_catalogs_object(tmp_path: Path) -> None:
    """One training object, the two stage-1 positions, 3 cm scan steps: 28 physical trials on one robot."""
    catalog = tmp_path / "one.yaml"
    catalog.write_text(
        "objects:\n"
        "  - {name: soup_can, set: training, shape: cylinder, size: [0.066, 0.066, 0.102], mass: 0.3,"
        " friction: 0.9}\n"
        "  - {name: cracker_box, set: novel, shape: box, size: [0.06, 0.16, 0.21]}\n"
    )
    knowledge = scan(catalog, sims=1, positions=(), step_m=0.03)
    assert knowledge.about["catalog_sha256"] == catalog_digest(catalog)
    for style in ("side", "top"):
        assert knowledge.objects(style) == ["soup_can"]
        for entry_ in knowledge.regions(style, "soup_can"):
            assert entry_.size_m == pytest.approx(CAN)
            assert entry_.position in {(-0.33, 0.14), (-0.39, 0.12)}
            assert all(width >= 0.03 for width in entry_.width_m)  # a held centre on every axis
            assert entry_.label_centre_m is not None
            # the palm goes to the can's face, give or take the scan's +-3 cm around the good offset
            assert all(abs(v) < 0.09 for v in entry_.true_palm_centre_m)
    path = tmp_path / "k.json"
    save_knowledge(knowledge, path)
    ordered = sorted(knowledge.entries, key=lambda e: (e.style, e.object, e.position))
    assert [e.to_dict() for e in load_knowledge(path).entries] == [e.to_dict() for e in ordered]


def test_the_shipped_knowledge_is_the_frozen_labs_scan() -> None:
    """knowledge.json is made from docs/fidelity/fidelity.json, never by hand: re-made, it is the same."""
    from graspling.tools.caregiver_knowledge import from_fidelity

    fidelity = Path(__file__).resolve().parents[2] / "docs" / "fidelity" / "fidelity.json"
    made = from_fidelity(fidelity)
    shipped = load_knowledge()
    ordered = sorted(made.entries, key=lambda e: (e.style, e.object, e.position))
    assert [e.to_dict() for e in shipped.entries] == [e.to_dict() for e in ordered]
    assert shipped.about["catalog_sha256"] == made.about["catalog_sha256"]


def test_the_check_prints_json_alone_and_a_bad_file_one_error_document(tmp_path: Path) -> None:
    import subprocess
    import sys

    command = [sys.executable, "-m", "graspling", "knowledge"]
    done = subprocess.run(
        [*command, "--check", "--poses", "1", "--sims", "1", "--json"], capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)  # PyBullet's own lines went to stderr
    for style in ("side", "top"):
        assert result[style]["n"] == 1 and result[style]["by_rule"] == 0
        assert 0.0 <= result[style]["first_correction_success"] <= 1.0
    bad = tmp_path / "bad.json"
    bad.write_text("[]")
    done = subprocess.run(
        [*command, "--check", "--knowledge", str(bad), "--json"], capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert json.loads(done.stdout)["error"]["code"] == "bad_input"


def test_icub_sims_own_catalog_needs_no_scan_and_its_copy_is_the_same_content(tmp_path: Path) -> None:
    """The experiment's choice: the shipped knowledge for icub-sim's catalog (by content, not by path)."""
    import shutil

    from graspling.services.coordinator.supervision.knowledge import ensure_knowledge, shipped_catalog

    source = ensure_knowledge(None, 1, tmp_path / "logs", cache=tmp_path / "cache")
    assert source.how == "shipped" and not (tmp_path / "logs").exists()
    copy = tmp_path / "catalog"
    shutil.copytree(shipped_catalog().parent, copy)
    assert ensure_knowledge(copy / "objects.yaml", 1, tmp_path / "logs", cache=tmp_path / "cache").how == "shipped"
