"""Sweeps: TOML specs of many runs, chunked Parquet results that resume, local or Dask workers."""

from .spec import SpecError, SweepSpec, load_spec, parse_spec

__all__ = ["SpecError", "SweepSpec", "load_spec", "parse_spec"]
