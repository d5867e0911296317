"""The experiment's choice of the featurizer's box: the configs ask for the thesis' box of the visible
points, a featurizer the experiment starts is told, and a trial refuses features of the other box."""

from __future__ import annotations

from pathlib import Path

import pytest

from graspling.services.coordinator.experiment import plan
from graspling.services.coordinator.experiment.journal import Journal
from graspling.services.coordinator.experiment.manager import ExperimentManager
from graspling.services.coordinator.experiment.trial import PerceptionMismatch
from graspling.services.coordinator.service import started_service_flags
from graspling.services.featurizer.featurizer import FeaturizerConfig
from graspling.services.featurizer.service import Config as FeaturizerServiceConfig
from graspling.services.featurizer.service import build_manager
from graspling.shared.config import load_config
from tests.coordinator.toylab import TOY_CONFIG, ToyLearner, ToyRobot

LEAN = TOY_CONFIG.with_overrides(
    exploration=("random",), curve_sizes=(), correction_sweep_steps=0, cv_repeats=1, sweep_thresholds=(), test_random=2
)


@pytest.mark.parametrize("name", sorted(plan.PRESETS))
def test_every_config_reaches_from_the_visible_points_box(name: str) -> None:
    assert plan.preset(name).bbox_kind == "visible"


def test_a_featurizer_the_experiment_starts_is_given_the_configs_box(tmp_path: Path) -> None:
    for kind in ("visible", "completed"):
        config = plan.apply_overrides(plan.thesis(), [f"bbox_kind={kind}"])
        flags = started_service_flags(config, tmp_path, None)["featurizer"]
        # the flags as the featurizer's own command line reads them
        service_config = load_config(FeaturizerServiceConfig, flags, "featurizer")
        assert service_config.features.bbox_kind == kind
        assert build_manager(service_config).featurizer.config.bbox_kind == kind


def test_a_box_kind_no_one_knows_is_refused_by_the_config_and_by_the_featurizer() -> None:
    with pytest.raises(ValueError, match="bbox_kind"):
        plan.apply_overrides(plan.thesis(), ["bbox_kind=hull"])
    with pytest.raises(ValueError, match="bbox_kind"):
        build_manager(FeaturizerServiceConfig(features=FeaturizerConfig(bbox_kind="hull")))


def test_a_run_journaled_before_the_choice_resumes_with_the_completed_box() -> None:
    old = plan.thesis().to_dict()
    del old["bbox_kind"]
    assert plan.config_from_dict(old).bbox_kind == "completed"
    assert plan.config_from_dict(plan.thesis().to_dict()).bbox_kind == "visible"


def _run(tmp_path: Path, robot: ToyRobot) -> Journal:
    journal = Journal(tmp_path / "coordinator.sqlite")
    manager = ExperimentManager(LEAN, "run", [robot], ToyLearner(tmp_path), journal)
    manager.run(("side",))
    return journal


def test_features_of_the_other_box_stop_the_run_and_say_how_to_mend_it(tmp_path: Path) -> None:
    with pytest.raises(PerceptionMismatch, match="--bbox-kind visible"):
        _run(tmp_path, ToyRobot(bbox_kind="completed"))


def test_every_attempt_records_the_box_it_reached_from(tmp_path: Path) -> None:
    journal = _run(tmp_path, ToyRobot())
    try:
        kinds = {extras["bbox_kind"] for _record, extras, _state in journal.trials()}
    finally:
        journal.close()
    assert kinds == {"visible"}
