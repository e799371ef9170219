"""What a sweep and a tune share: the spec fields (:mod:`.fields`), the store (:mod:`.store`), the runner
(:mod:`.runner`: this process, local worker processes or a Dask cluster).

The package sits below :mod:`pbrlab.sweep` and :mod:`pbrlab.tune` (which never import each other) and imports
nothing here, so that ``import pbrlab.jobs.store`` loads no more than the store.
"""
