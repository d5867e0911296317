"""Process supervision: start, watch, restart and stop graspling's processes.

``launcher`` runs a zenoh router and services as supervised child processes (what `graspling up` runs);
``stack`` is the experiment's use of it: find the services an experiment needs alive on the bus and start
the missing ones. Which services exist, and which run per robot, comes from ``graspling.shared.services``.

This package imports nothing at import time: the router child runs ``launcher`` with zenoh alone.
"""
