"""Identification of model parameters from measured FRFs (pure numerics)."""
