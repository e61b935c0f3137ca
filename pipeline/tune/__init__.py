"""Calibration of the M2 speed PID: modal tables, sensitivity families, brute-force tuning (pure numerics)."""
