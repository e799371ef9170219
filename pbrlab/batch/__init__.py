"""The batch engine: thousands of closed loops at once (compiled with numba)."""

from .engine import CHUNK, KINDS, METRICS, RUN_COLUMNS, TUNINGS, BatchResult, simulate_batch

__all__ = ["CHUNK", "KINDS", "METRICS", "RUN_COLUMNS", "TUNINGS", "BatchResult", "simulate_batch"]
