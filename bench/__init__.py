"""Benchmarks (``make bench``): each ``bench/b_*.py`` module has ``run() -> None`` that measures
side by side in one run and prints its ratios."""
