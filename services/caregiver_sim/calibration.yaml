# The simulated caregiver's grasp rules, written by `python -m graspling.services.caregiver_sim.calibrate` (docs/caregiver.md).
about:
  made: preliminary
rules:
  side:
    base_m: [0.01, 0.005, 0.01]
    per_size: [[0, 0, 0], [0, 0, 0], [0, 0, 0]]
    notes: {source: "27-point probe on soup_can"}
  top:
    base_m: [0.0, 0.0, 0.01]
    per_size: [[0, 0, 0], [0, 0, 0], [0, 0, 0]]
    notes: {source: "guess"}
