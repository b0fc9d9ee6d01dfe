# ruff: noqa: F821 (variant is defined by ../variants.py, which runs this file)
# needs tried.patch (ExplorationParams.stall_cycles, value_delay)
VARIANTS = {
    "stall150": variant(best_points=1, stall_cycles=150),
    "d20+stall150": variant(best_points=1, value_delay=20, stall_cycles=150),
}
