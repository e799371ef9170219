"""The batch engine: thousands of closed loops at once (the compiled loop of pbrlab.loop)."""

from .engine import CHUNK, METRICS, RUN_COLUMNS, BatchResult, pack_runs, simulate_batch

__all__ = ["CHUNK", "METRICS", "RUN_COLUMNS", "BatchResult", "pack_runs", "simulate_batch"]
