"""`python -m twin.filters`: the baseline estimators against the ground truth of a dataset (twin/data/evaluate.py)."""

from twin.data.evaluate import main

if __name__ == "__main__":
    from twin.cli import run_main

    raise SystemExit(run_main(main))
