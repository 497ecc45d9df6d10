"""`python -m twin.dataset`: many twin runs for Kalman / particle filter work, with splits (twin/data/dataset.py)."""

from twin.data.dataset import main

if __name__ == "__main__":
    from twin.cli import run_main

    raise SystemExit(run_main(main))
