"""Studies of the tool against many synthetic campaigns (``python -m studies.NAME``), not speed targets."""
