"""The comparison harness: the paper's laws and the baselines on the same scenario.

:mod:`.methods` (every method by name, built from one scenario), :mod:`.harness` (runs,
metrics, random starts), :mod:`.report` (CSV, table, figures), :mod:`.points` (several
feature points: least-squares laws and a realizable pose trajectory); the command is
:mod:`visadapt.cli.compare` (``visadapt compare``).
"""
