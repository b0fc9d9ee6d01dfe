# the kept change, side by side with the setting before it
VARIANTS = {"current": variant(best_points=1), "top30": variant(best_points=30), "top60": variant(best_points=60)}
