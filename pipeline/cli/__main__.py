"""``python -m pipeline.cli``: the ``benchcal`` console script."""

from pipeline.cli import run

if __name__ == "__main__":
    run()
