# ruff: noqa: F821 (variant is defined by ../variants.py, which runs this file)
# needs tried.patch (WindowedLeastSquares tangent_fit, ExplorationParams.value_delay)
VARIANTS = {
    "tan": variant(best_points=1, estimator_options={"tangent_fit": True}),
    "tan+delay20": variant(best_points=1, value_delay=20, estimator_options={"tangent_fit": True}),
}
