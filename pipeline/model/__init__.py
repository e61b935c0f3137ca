"""The bench model: parameters, state spaces, FRFs, modes and requirement metrics (pure numerics, no I/O)."""
