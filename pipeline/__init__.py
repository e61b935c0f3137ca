"""benchcal: identified driveline models and calibrated M2 speed-controller gains for a transmission HiL bench."""

__version__ = "0.2.0"
