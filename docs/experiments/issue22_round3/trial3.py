"""``handctl sweep --trial trial3:trial`` (with this folder on PYTHONPATH): the gait trial with
3 degree turns instead of the default."""

from handctl.benchmarks.trials import gait_trial


def trial(condition: dict, seed: int) -> dict:
    return gait_trial({**condition, "step_deg": 3.0}, seed)
