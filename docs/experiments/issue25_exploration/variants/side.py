# the setting before this round, for the side-by-side on the reported seeds
VARIANTS = {"best1": variant(best_points=1)}
