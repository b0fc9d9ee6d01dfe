# ruff: noqa: F821 (variant is defined by ../variants.py, which runs this file)
# needs tried.patch (ExplorationParams.value_delay)
VARIANTS = {
    "delay20": variant(best_points=1, value_delay=20),
    "delay10": variant(best_points=1, value_delay=10),
}
