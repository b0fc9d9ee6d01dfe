"""Issue 22, rounds 4 and 5: one line per condition of a sweep's ``results.jsonl`` (the gait trials).

    python docs/experiments/issue22_round4/table.py DIR [DIR ...]

reached (>= 90 % of the goal, no drop) / drops (simulator truth) / rotation median (min-max) /
rate median / drift after the first cycle (median over runs with one) / slides and lifts
(medians per run) / the gait + controller budget (median) / thumb explored / ends.
"""

import collections
import json
import sys
from pathlib import Path

import numpy as np


def rows(folder: Path):
    by = collections.defaultdict(list)
    for line in (folder / "results.jsonl").read_text().splitlines():
        r = json.loads(line)
        if "result" in r and r["result"]:
            by[r["condition"]].append(r["result"])
    return by


def main() -> None:
    for folder in map(Path, sys.argv[1:]):
        for condition, rs in rows(folder).items():
            deg = np.rad2deg([r["rotation_rad"] for r in rs])
            rate = np.median([r["rotation_rate_rad_s"] for r in rs])
            drift = [
                r["drift_after_first_median_m"] for r in rs if r.get("drift_after_first_median_m")
            ]
            slides = np.median([r.get("slides", 0) for r in rs])
            lifts = np.median([r.get("lifts", 0) for r in rs])
            budget = [
                r["timing"]["schedule_and_controller_per_plant"] for r in rs if r.get("timing")
            ]
            thumb = sum(1 for r in rs if r["explorations_per_finger"].get("th", 0) > 0)
            ends = collections.Counter(
                "drop" if r["dropped"] else (r.get("gait_failure") or r["gait_end"] or "")[:28]
                for r in rs
            )
            print(
                f"{folder.name} {condition}: n {len(rs)}, reached {sum(r['success'] for r in rs)}, "
                f"drops {sum(bool(r['dropped']) for r in rs)}, rotation median {np.median(deg):.1f} "
                f"({deg.min():.1f}-{deg.max():.1f}) deg, rate {rate:.3f} rad/s, drift "
                f"{1e3 * np.median(drift) if drift else float('nan'):.1f} mm ({len(drift)} runs), "
                f"slides {slides:.0f}, lifts {lifts:.0f}, budget "
                f"{np.median(budget) if budget else float('nan'):.2f}, "
                f"thumb explored {thumb}/{len(rs)}, cycles median "
                f"{np.median([r['cycles_completed'] for r in rs]):.0f}, ends {dict(ends)}"
            )


if __name__ == "__main__":
    main()
