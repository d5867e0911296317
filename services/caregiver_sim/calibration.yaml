# The simulated caregiver's grasp rules, written by `python -m graspling.services.caregiver_sim.calibrate` (docs/caregiver.md).
about:
  made: '2026-12-14'
  object_extents_m:
    soup_can: [0.066, 0.066, 0.102]
    tennis_ball: [0.066, 0.066, 0.066]
    water_bottle: [0.062, 0.062, 0.135]
    tea_box: [0.07, 0.07, 0.07]
    pill_bottle: [0.045, 0.045, 0.1]
rules:
  side:
    base_m: [0.01, 0.01, 0.015]
    per_size:
    - [0.0, 0.0, 0.0]
    - [0.0, 0.0, 0.0]
    - [0.0, 0.0, 0.0]
    notes:
      per_object_best_m: {}
      objects: [soup_can, tennis_ball, tea_box, pill_bottle, water_bottle]
      positions:
      - [-0.355, 0.165]
      grid_points: 135
      grid_cm:
      - [0.0, 2.0, 3]
      - [-1.0, 1.0, 3]
      - [0.0, 2.0, 3]
      grid_success_rate: 0.756
      success_at_rule_point: 1.0
      tactile_truth_agreement: 0.993
      sweep_s: 143.7
      rule_point: the middle of the block of grid points where all five objects held (x 0-2, y 1, z 1-2 cm)
      check_with_noise:
        noise_m: 0.003
        objects: [soup_can, tennis_ball, tea_box, pill_bottle, water_bottle, juice_box, cup, spray_can, toy_block,
          yogurt_pot]
        positions:
        - [-0.355, 0.165]
        - [-0.38, 0.145]
        trials: 20
        held_rate: 1.0
        tactile_rate: 0.95
        mean_palm_error_mm: 0.917
  top:
    base_m: [0.0, 0.007, -0.005]
    per_size:
    - [0.0, 0.0, 0.0]
    - [0.0, 0.0, 0.0]
    - [0.0, 0.0, 0.0]
    notes:
      per_object_best_m: {}
      objects: [soup_can, tennis_ball, tea_box, pill_bottle, water_bottle]
      positions:
      - [-0.355, 0.165]
      grid_points: 135
      grid_cm:
      - [-1.0, 1.0, 3]
      - [-1.0, 1.0, 3]
      - [-1.0, 1.0, 3]
      grid_success_rate: 0.867
      success_at_rule_point: 1.0
      tactile_truth_agreement: 0.896
      sweep_s: 229.2
      rule_point: the middle of the block of grid points where all five objects held (x -1-1, y 0-1, z -1-0 cm)
      check_with_noise:
        noise_m: 0.003
        objects: [soup_can, tennis_ball, tea_box, pill_bottle, water_bottle, juice_box, cup, spray_can, toy_block,
          yogurt_pot]
        positions:
        - [-0.355, 0.165]
        - [-0.38, 0.145]
        trials: 20
        held_rate: 1.0
        tactile_rate: 0.95
        mean_palm_error_mm: 2.13
