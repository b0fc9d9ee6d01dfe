# ruff: noqa: F821 (variant is defined by ../variants.py, which runs this file)
# the third round's setting on the fourth round's code (beside the reported sets)
VARIANTS = {"before": variant(gain=0.05, max_speed=0.0, value_delay=0)}
