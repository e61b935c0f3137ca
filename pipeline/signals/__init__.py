"""Signals: excitations, time-domain simulation, sensor models (pure numerics, no I/O)."""
