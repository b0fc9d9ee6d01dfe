# ruff: noqa: F821 (variant is defined by ../variants.py, which runs this file)
# the setting before this round (best_points 1)
VARIANTS = {"current": variant(best_points=1)}
