# ruff: noqa: F821 (variant is defined by ../variants.py, which runs this file)
# the kept change, side by side with the setting before it
VARIANTS = {
    "current": variant(best_points=1),
    "top30": variant(best_points=30),
    "top60": variant(best_points=60),
}
