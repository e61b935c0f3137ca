"""Studies of the tool against many synthetic campaigns (``python -m studies.NAME``), not speed targets.

A study runs as ``benchcal`` does: the command's process defaults (:mod:`pipeline.process`) are applied here,
before any study module loads numpy.
"""

from pipeline.process import apply_process_defaults

apply_process_defaults()
