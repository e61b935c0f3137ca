"""Speed targets of benchcal (``make bench``): each benchmark prints ratios against a baseline run alongside."""
