"""Tools that measure or calibrate the simulated lab; none of them is part of a running service.

    python -m graspling.tools.reliability --tries 20          # grasp success at the good offsets
    python -m graspling.tools.success_map --out docs/img      # success against the palm's offset
    python -m graspling.tools.body_errors --seeds 8           # how far the palm errs, by error source
    python -m graspling.tools.calibrate_caregiver --help      # the caregiver's grasp rules

They may import the services' plain logic and the CLI's helpers; no service imports them.
"""
