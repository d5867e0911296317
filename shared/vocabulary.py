"""The words of the experiment every component shares: grasp styles, model families, trial phases.

"Stage" meant two things; they have a name each:

* a :data:`ModelFamily` is what the learner fits and predicts with: the ``stage1`` model (offsets from the
  object's features), the ``stage2`` model (the caregiver's correction on top of stage 1's prediction), or the
  ``control`` model (offsets from the features straight to the corrected outcome);
* a :data:`TrialPhase` is the part of the experiment a trial belongs to: ``stage1`` exploration, ``stage2``
  corrections, or the ``test`` on objects and positions the models have not seen.

::

    from graspling.shared.vocabulary import GRASP_STYLES, GraspStyle

    def opposite(style: GraspStyle) -> GraspStyle:
        return GRASP_STYLES[1 - GRASP_STYLES.index(style)]
"""

from __future__ import annotations

from typing import Literal, get_args

GraspStyle = Literal["side", "top"]  # side: palm parallel to the object's right face; top: palm down onto it
GRASP_STYLES: tuple[GraspStyle, ...] = get_args(GraspStyle)

ModelFamily = Literal["stage1", "stage2", "control"]  # the models the learner fits for a style
MODEL_FAMILIES: tuple[ModelFamily, ...] = get_args(ModelFamily)

TrialPhase = Literal["stage1", "stage2", "test"]  # the part of the experiment a trial record belongs to
TRIAL_PHASES: tuple[TrialPhase, ...] = get_args(TrialPhase)

# Stage-1 trial conditions: ``explore-<strategy>`` is a try whose held grasp is a label (random, guided, the
# operator); an explorer whose label is an estimate (region: the success region's centre) marks its tries
# ``probe-<strategy>``, which teach stage 1 nothing, and the reach at its label ``label-<strategy>``.
PROBE_PREFIX = "probe-"
LABEL_PREFIX = "label-"
