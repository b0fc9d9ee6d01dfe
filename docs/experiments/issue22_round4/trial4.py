"""``handctl sweep --trial trial4:before`` (with this folder on PYTHONPATH): the gait trial
from the demo's grasp without the support constraint (12 starts: the shipped
``shadow-8cdb123a0e24d3e2dd41``), for the side-by-side tables while the support grasp was the
default of the branch; the same as ``handctl.benchmarks.trials:gait_trial`` on main, where the
support grasp is the option ``gait_trial_support``."""

from handctl.benchmarks.exp_demo import demo_setup
from handctl.benchmarks.trials import gait_trial


def before(condition: dict, seed: int) -> dict:
    return gait_trial(condition, seed, base=demo_setup(grasp_support=None, grasp_starts=12))
