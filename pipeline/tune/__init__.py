"""Calibration of the M2 speed PID: modal tables, sensitivity families, brute-force tuning (pure numerics)."""

#: Tuning modes: one pair, one gain set for all pairs, a gain set per pair.
MODES: tuple[str, ...] = ("single", "robust", "scheduled")
