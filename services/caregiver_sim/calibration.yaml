# The simulated caregiver's grasp rules, written by `python -m graspling.services.caregiver_sim.calibrate` (docs/caregiver.md).
about:
  made: '2026-12-13'
  object_extents_m:
    soup_can: [0.066, 0.066, 0.102]
    juice_box: [0.045, 0.065, 0.105]
    tea_box: [0.07, 0.07, 0.07]
rules:
  side:
    base_m: [0.0, 0.0, 0.01]
    per_size:
    - [0.0, 0.0, 0.0]
    - [0.0, 0.0, 0.0]
    - [0.0, 0.0, 0.0]
    notes:
      objects: &id001 [juice_box, soup_can, tea_box]
      positions:
      - [-0.35, 0.15]
      grid_points: 72
      grid_cm:
      - [0.0, 1.0, 2]
      - [-1.0, 2.0, 4]
      - [-1.0, 1.0, 3]
      grid_success_rate: 0.708
      success_at_rule_point: 1.0
      tactile_truth_agreement: 0.792
      sweep_s: 117.4
      check_with_noise:
        noise_m: 0.003
        objects: [soup_can, juice_box, tea_box, spray_can, water_bottle, coffee_can]
        positions:
        - [-0.355, 0.165]
        - [-0.38, 0.145]
        trials: 12
        held_rate: 0.833
        tactile_rate: 0.75
        mean_palm_error_mm: 0.603
  top:
    base_m: [0.0, 0.01, 0.0075]
    per_size:
    - [0.0, 0.0, 0.0]
    - [0.0, 0.0, 0.0]
    - [0.0, 0.0, 0.0]
    notes:
      objects: *id001
      positions:
      - [-0.35, 0.15]
      grid_points: 72
      grid_cm:
      - [-1.0, 0.0, 2]
      - [1.0, 4.0, 4]
      - [-0.75, 0.75, 3]
      grid_success_rate: 0.625
      success_at_rule_point: 1.0
      tactile_truth_agreement: 0.806
      sweep_s: 121.3
      check_with_noise:
        noise_m: 0.003
        objects: [soup_can, juice_box, tea_box, spray_can, water_bottle, coffee_can]
        positions:
        - [-0.355, 0.165]
        - [-0.38, 0.145]
        trials: 12
        held_rate: 0.917
        tactile_rate: 0.75
        mean_palm_error_mm: 2.156
