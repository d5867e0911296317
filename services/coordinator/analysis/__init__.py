"""The offline analysis of a run: what metrics.json says (``metrics``, from the journal's records and
replies, with ``statistics`` and ``effects`` and the thesis' own numbers in ``thesis``), the report
(``report``) and the comparison of several runs (``compare``).

Nothing here runs a trial or touches a bus: a finished run folder is enough.
``python -m graspling.services.coordinator.analysis.report runs/<id>`` rebuilds its report.
"""
