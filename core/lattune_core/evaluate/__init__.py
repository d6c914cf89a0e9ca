"""Evaluation: many closed-loop runs of one problem, serially, in threads or on Dask.

:mod:`.evaluator` is the one path every tuner's runs go through; :mod:`.cluster` (Dask)
is imported only when a run asks for a cluster; :mod:`.compute` parses where runs go.
"""
