"""Many runs: the paper study (and, later, batch engine, sweeps, stores)."""
