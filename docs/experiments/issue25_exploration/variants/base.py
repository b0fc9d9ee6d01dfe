# the setting before this round (best_points 1)
VARIANTS = {"current": variant(best_points=1)}
