"""The experiment of thesis §6.5 as plain logic, written against the lab's two small interfaces.

``plan`` decides everything before a trial runs (configs, objects, poses, seeds, trial keys); ``trial``
runs one reach-grasp-lift; ``exploration`` proposes stage-1 offsets; ``journal`` records every attempt
and step so a run resumes; ``pool`` shares the work among robots; ``lab`` declares the robot and the
learner; ``progress`` shows what runs. ``context`` holds a run's :class:`RunContext`; the modes are
functions over it (``stage1``, ``stage2``, ``testing``, ``evaluation``, with ``attempts`` and ``models``
beneath them), and ``manager`` runs them in the thesis' order. Nothing here opens a bus: the bus adapter
and the service entry point sit beside this package.
"""
