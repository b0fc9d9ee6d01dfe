"""What the round-4 scripts print of a demo run's summary, one line."""

import time

import numpy as np


def line(label: str, s: dict, t0: float) -> str:
    """``label``, rotation, drop, explorations, cycles, drift, wall time since ``t0``, end."""
    drift = s["periodic"]["drift_after_first_median_m"]
    return (
        f"{label}: {np.rad2deg(s['rotation_rad']):6.1f} deg{' DROP' if s['dropped'] else ''}"
        f"  rate {s['rotation_rate_rad_s']:.3f}  explorations {s['explorations_per_finger']}"
        f"  cycles {s['periodic']['cycles_completed']}"
        f"  drift {'-' if drift is None else f'{1e3 * drift:.1f} mm'}"
        f"  [{time.perf_counter() - t0:.0f} s]  end: {s['gait_end_reason'][:150]}"
    )
