"""Figures and documents from result objects (never recomputing the physics)."""
