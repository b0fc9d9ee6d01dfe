# ruff: noqa: F821 (variant is defined by ../variants.py, which runs this file)
# needs ExplorationParams.value_lead, which is not in tried.patch (see the README)
VARIANTS = {
    "lead20": variant(best_points=1, value_lead=20.0),
    "lead10": variant(best_points=1, value_lead=10.0),
}
