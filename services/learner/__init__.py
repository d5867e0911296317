"""The learner service: the trial store, RReliefF feature selection and the per-axis GPRs (thesis §5.2-5.4).

Everything here except :mod:`graspling.services.learner.service` is plain Python that knows nothing of the
bus; see docs/learner.md.
"""
