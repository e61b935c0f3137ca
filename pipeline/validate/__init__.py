"""Validation of the model against the experiment (Sect. 5).

Validation of the model against the experiment (Sect. 5): FRF errors, requirements on measured FRFs, step tests
against their simulation, and the linearity checks that explain a mismatch.
"""
