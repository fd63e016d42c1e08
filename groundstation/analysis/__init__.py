"""Analysis of recordings: load, metrics, plots, report, rerun; ``analyze`` (analyze.py)."""
