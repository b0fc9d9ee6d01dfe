# ruff: noqa: F821 (variant is defined by ../variants.py, which runs this file)
# the setting before this round, for the side-by-side on the reported seeds
VARIANTS = {"best1": variant(best_points=1)}
