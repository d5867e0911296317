"""The contract is defined once: grasp styles, model families and trial phases, the catalog parser, the
grasp-surface rule of the experiment, the feature names, and every key string in the key table."""

from __future__ import annotations

import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
CODE = [path for folder in ("shared", "services", "graspling") for path in sorted((REPO / folder).rglob("*.py"))]


def places(pattern: str) -> list[str]:
    """``file:line`` of every line of the product's code that matches ``pattern``."""
    regex = re.compile(pattern)
    found = []
    for path in CODE:
        for number, line in enumerate(path.read_text().splitlines(), 1):
            if regex.search(line):
                found.append(f"{path.relative_to(REPO)}:{number}")
    return found


def test_the_grasp_styles_and_both_stages_are_spelled_in_the_vocabulary_only() -> None:
    # (the learner's SQL CHECK constraint spells the styles too: SQL, not Python, so it is not matched)
    spelled = places(r"""Literal\[\s*["']side["'], ["']top["']|(?<!IN )\(\s*["']side["'], ["']top["']\s*\)""")
    assert all(p.startswith("shared/vocabulary.py") for p in spelled), spelled
    stages = places(r"""Literal\[\s*["']stage1["'], ["']stage2["']""")
    assert all(p.startswith("shared/vocabulary.py") for p in stages), stages
    assert not places(r"^\s*(Style|STYLES|Stage|ModelStage)\s*[:=]"), "a second name for a vocabulary word"


def test_the_catalog_has_one_parser() -> None:
    parsers = places(r"^def load_catalog\w*\(")
    assert parsers == [p for p in parsers if p.startswith("shared/catalog.py")] and len(parsers) == 1, parsers


def test_the_experiment_and_the_caregiver_aim_at_the_one_surface_rule() -> None:
    defined = places(r"^def surface_centre\(")
    assert any(p.startswith("shared/grasp_surface.py") for p in defined), defined
    assert len(defined) == 1 and defined[0].startswith("shared/grasp_surface.py"), defined
    # icub-sim's own trials (fidelity maps, benches) apply it to the object's true footprint box
    icub_trials = (REPO / "services/icub_sim/trial.py").read_text()
    assert "from graspling.shared.grasp_surface import surface_centre" in icub_trials
    caregiver_rules = (REPO / "services/caregiver_sim/rules.py").read_text()
    assert "from graspling.shared.grasp_surface import surface_centre" in caregiver_rules


def test_the_feature_names_are_declared_once() -> None:
    assert places(r"^FEATURE_NAMES\b") == [p for p in places(r"^FEATURE_NAMES\b") if "shared/feature_schema" in p]
    assert len(places(r"^FEATURE_COUNT\s*=")) == 1


def test_no_key_string_is_spelled_outside_the_key_table() -> None:
    key = r"""["'](icub|world|kinect|featurizer|learner|caregiver|tf|coordinator)/[a-z_]+(/[a-z_]+)*["']"""
    spelled = [p for p in places(key) if not p.startswith("shared/keys.py")]
    assert not spelled, f"key strings outside shared/keys.py: {spelled}"
