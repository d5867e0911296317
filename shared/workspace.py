"""Where on the table the experiment happens: the two stage-1 positions and the band of random poses.

The coordinator plans with these; the simulated robot's and caregiver's own tools (the reliability table,
the success maps, the caregiver's calibration) measure at the same places, and a lab with a real robot
would put its marks there. Robot frame: x backward (more negative = farther from the body), y to the
right, in m; yaw in rad. Measured in docs/experiment.md, "Where the robot can work": icub-sim's arm
reaches, grasps and lifts 10 cm with both styles across this band.

    python -c "from graspling.shared import workspace; print(workspace.FIXED_POSITIONS)"
"""

from __future__ import annotations

# The two fixed stage-1 positions (thesis Figure 7.1 a, b), near and far: they differ mainly in x, as the
# thesis' do.
FIXED_POSITIONS: tuple[tuple[float, float], ...] = ((-0.355, 0.165), (-0.38, 0.145))

# The band random poses are drawn from (stage 2, tests): small, because only there can the simulated arm
# use both styles, so every pose can be tried with every style and condition.
RANDOM_X_M: tuple[float, float] = (-0.385, -0.345)
RANDOM_Y_M: tuple[float, float] = (0.13, 0.19)
RANDOM_YAW_RAD: tuple[float, float] = (-0.3, 0.3)  # the objects stand roughly facing the robot
