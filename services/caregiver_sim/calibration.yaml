# The simulated caregiver's grasp rules, written by `python -m graspling.tools.calibrate_caregiver` (docs/caregiver.md).
about: {made: '2026-12-18', from: "graspling fidelity --sims 2 --positions=-0.45,-0.03;-0.33,0.0 (docs/fidelity.md)"}
rules:
  side:
    base_m: [0.03618, 0.0079, 0.01002]
    per_size:
    - [0.0, 0.0, 0.0]
    - [0.0, 0.0, 0.0]
    - [0.0, 0.0, 0.0]
    min_palm_height_m: 0.05
    notes:
      regions: 37
      fit_rms_cm: [0.63, 0.99, 1.05]
      held_out_rms_cm: {one spot: 0.97, with size: 1.12}
      spot_inside_the_region: 21 of 37 object-positions (every axis)
      fitted_to: graspling fidelity success regions, commit 8d24c63
      command: graspling fidelity --sims 2 --json --no-progress --positions=-0.45,-0.03;-0.33,0.0
      objects: [cup, juice_box, pill_bottle, soup_can, spray_can, tea_box, tennis_ball, toy_block, water_bottle,
        yogurt_pot]
      positions:
      - [-0.45, -0.03]
      - [-0.39, 0.12]
      - [-0.33, 0.0]
      - [-0.33, 0.14]
  top:
    base_m: [0.02883, -0.00031, 0.0047]
    per_size:
    - [0.0, 0.0, 0.0]
    - [0.0, 0.0, 0.0]
    - [0.0, 0.0, 0.0]
    notes:
      regions: 36
      fit_rms_cm: [1.03, 1.02, 0.83]
      held_out_rms_cm: {one spot: 1.02, with size: 1.16}
      spot_inside_the_region: 26 of 36 object-positions (every axis)
      fitted_to: graspling fidelity success regions, commit 8d24c63
      command: graspling fidelity --sims 2 --json --no-progress --positions=-0.45,-0.03;-0.33,0.0
      objects: [cup, juice_box, pill_bottle, soup_can, spray_can, tea_box, tennis_ball, toy_block, water_bottle,
        yogurt_pot]
      positions:
      - [-0.45, -0.03]
      - [-0.39, 0.12]
      - [-0.33, 0.0]
      - [-0.33, 0.14]
