import json
import sys

import conefix  # noqa: F401
import numpy as np

from handctl.benchmarks import exp_demo
from handctl.planning.cycles import hand_frame_points
from handctl.planning.gait import FingerGait

kw = json.loads(sys.argv[1])
seed = int(sys.argv[2])
orig = FingerGait._enter
ctl = {}


def enter(self, t, state, step="", finger=None, note=""):
    c = getattr(self, "_ctrl", None)
    orig(self, t, state, step, finger, note)
    if c is None:
        return
    est = c.estimator
    rows = self.hand.finger_indices(self.params.grasp_fingers)
    ph = hand_frame_points(self.hand.T_world_base, est.p_world[rows])
    home = (
        hand_frame_points(self.hand.T_world_base, self.home[rows]) if self.home is not None else ph
    )
    d = np.linalg.norm(ph - home, axis=1) * 1000
    jm = self.joint_margins(c)
    print(
        f"{t:6.2f} {state:8s} {step:8s} {str(finger):4s} ang {np.rad2deg(self.angle):5.1f} off-home mm "
        + " ".join(f"{f}:{x:4.1f}" for f, x in zip(self.params.grasp_fingers, d, strict=False))
        + " jm "
        + " ".join(f"{v:.2f}" for v in jm.values())
        + f" | {note[:80]}"
    )


FingerGait._enter = enter
oc = FingerGait.__call__


def call(self, t, obs, ctrl):
    self._ctrl = ctrl
    return oc(self, t, obs, ctrl)


FingerGait.__call__ = call
gp = exp_demo.hand_gait_params("shadow", **kw)
s = exp_demo.run_demo(
    seed=seed, degrees=float(sys.argv[3]) if len(sys.argv) > 3 else 90, gait_params=gp
)
print(np.rad2deg(s["rotation_rad"]), s["gait_end_reason"][:200])
