# ruff: noqa: F821 (variant is defined by ../variants.py, which runs this file)
# issue 25, the climb: the first screen, on the five failures of 0-49 and five others
# (seeds 3,5,28,32,43,0,1,2,4,6). The shrinkage judged on the tangent part of the gradient
# ("st") needs WindowedLeastSquares(shrink_tangent=True), whose code was not kept (36/50 and 8
# contacts lost on 0-49 with gain 0.15 and the 15 mm/s cap)
before = dict(gain=0.05, max_speed=0.0, value_delay=0)
VARIANTS = {
    "cur": variant(**before),
    "g10c15": variant(gain=0.10, max_speed=0.015, value_delay=0),
    "g15c15": variant(gain=0.15, max_speed=0.015, value_delay=0),
}
