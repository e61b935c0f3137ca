"""Stages: each one loads its inputs, calls the numerical core and saves its outputs (no physics here)."""
