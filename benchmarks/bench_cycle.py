"""Control-cycle benchmark: one full controller cycle on realistic observations; the closed loop.

Scene: the MuJoCo Fig. 5 experiment (``handctl.benchmarks.harness.build(Setup(), seed)`` with
:class:`handctl.run.scenarios.Fig5Schedule`): the Shadow Hand grasps the frozen 5 cm sphere with T,
F, M and R, releases it, relaxes R to a light touch and rotates the sphere by 5 deg, paper noise on.

1. Closed loop: the whole episode (plant + controller + schedule + logging,
   :class:`handctl.run.episode.Episode`) runs ``--episodes`` times. Its real-time factor is
   simulated
   time over wall time; the plant's own calls (observe, truth, apply, step) and the controller's
   are timed in place, which gives the plant-only share. Each episode is the same run (seeded).
2. Replay: the observations of the first episode are fed again, ``--replays`` times, to a copy
   of the controller as it was before the episode, with the same schedule. The controller is a
   function of its inputs, so every replayed cycle sees the state it had in the closed loop
   (checked: the replayed commands equal the closed loop's, bit for bit). Each
   ``controller.step(obs)`` is timed, with ``controller.profile`` on for the per-phase breakdown
   (``controller.timing_ns``, phases ``handctl.controller.control.PHASES``).

Rows (median / p95 per call, in microseconds):
- ``shadow/cycle/4-contacts``: one ``controller.step`` with four engaged contacts (kinematics,
  Jacobians, contact and pose estimation, force plan, control law, IK); the target row;
- ``shadow/cycle/phase/<name>``: its phases;
- ``shadow/cycle/fig5/<phase>``: one step by the experiment's phase (``relax`` plans twice: the
  handoff blends the plans with and without the relaxing finger);
- ``shadow/cycle/all``: every cycle of the episode (the approach too);
- ``shadow/closed-loop/cycle``: one whole closed-loop cycle (wall time per control period);
  ``.../plant`` (observe + truth + apply + step; ``.../plant/<call>`` each), ``.../controller``
  (``step`` in place), ``.../schedule+logging`` (the rest: ``.../schedule``, the schedule's call,
  and ``.../logging+loop``, the log's row and the loop around the calls).
- ``kernels/first-step/cold-cache``: the first ``controller.step`` of a fresh process whose numba
  cache is empty (the kernels compile), in a subprocess with its own ``NUMBA_CACHE_DIR``;
  ``kernels/first-step/warm-cache``: the same in a later process (the kernels load from the
  cache) (``.../cpu``: the process's CPU time over the same step, steadier than the wall time
  on a shared machine), both after a first call of Pinocchio's kinematics and of the force
  planner (their first-time costs are paid there); ``kernels/import``: importing the
  controller (numba included) in that process. Each n = 1 (one process);
  ``kernels/steady-step``: the steps after it on the same synthetic observation (median of
  200).
Ratios: ``closed-loop realtime factor`` (median over episodes), ``plant share of closed loop``,
``controller share of closed loop``, ``plant-only realtime factor``, ``closed loop / plant-only
realtime factor`` (issue 24's target >= 0.8), ``controller / plant (closed loop)`` and
``schedule+logging / plant (closed loop)`` (the two parts of that budget, each episode's sums),
``observe / step (closed loop)`` (medians of the calls), ``cycle 4-contacts / target``,
``cycle 4-contacts / kinematics phase`` (medians).
3. The finger gait's budget (issue 22; ``--gait-degrees``, 30 by default, 0 skips it): the
   demo's gait asked for that rotation, one closed loop with its planner (the schedule), the
   controller and the plant timed in place (:meth:`handctl.run.episode.Episode.timing`);
   ratios ``gait: (schedule + controller) / plant`` (the target: < 1), ``gait: schedule /
   plant`` and ``gait: controller / plant``; JSON ``closed_loop.gait``.
Targets: median cycle <= 60 us, closed loop >= 15x real time (issue 12).

Run: ``handctl bench cycle [--json FILE] [--episodes N] [--replays N] [--seed S]
[--no-compile-probe] [--gait-degrees D]``.
"""

from __future__ import annotations

import argparse
import copy
import gc
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from handctl.benchmarks.common import Timing, print_table, report, write_json
from handctl.benchmarks.harness import COUPLED_HELP, HANDS, build, hand_setup
from handctl.cli.args import file_path, integer, seed, standalone
from handctl.controller.control import PHASES
from handctl.run.episode import Episode
from handctl.run.scenarios import Fig5Params, Fig5Schedule

TARGET_CYCLE_US = 60.0
TARGET_REALTIME_FACTOR = 15.0
FIG5_PHASES = Fig5Schedule.PHASES
#: the plant's calls in one closed-loop cycle, in the order the episode makes them
PLANT_CALLS = ("observe", "truth", "apply", "step")


def _timing(name: str, samples_ns) -> Timing:
    us = np.asarray(samples_ns, dtype=float) * 1e-3
    return Timing(name, float(np.median(us)), float(np.percentile(us, 95)), int(us.size))


class _Timed:
    """``fn`` with each call's duration [ns] appended to ``samples`` (a per-cycle accumulator)."""

    def __init__(self, fn, samples: list):
        self.fn, self.samples = fn, samples

    def __call__(self, *args, **kwargs):
        clock = time.perf_counter_ns
        t0 = clock()
        out = self.fn(*args, **kwargs)
        self.samples.append(clock() - t0)
        return out


class _NoPlant:
    """The plant calls a schedule makes (freeze and release the object), as no-ops for replay."""

    def freeze_object(self) -> None:
        pass

    def release_object(self) -> None:
        pass


def _closed_loop(
    seed: int,
    params: Fig5Params,
    hand_name: str = "shadow",
    coupled: bool = False,
) -> dict:
    """One Fig. 5 episode of a hand with its object, instrumented; returns its per-cycle figures
    and what replay needs (``coupled``: the coupled hand)."""
    hand, _, plant, ctrl = build(hand_setup(hand_name, coupled=coupled), seed)
    pristine = copy.deepcopy(ctrl, memo={id(hand): hand})  # the controller before the episode
    plant_ns: list[int] = []
    ctrl_ns: list[int] = []
    schedule_ns: list[int] = []
    starts: list[int] = []  # each cycle begins with observe()
    observations = []

    def observe():
        starts.append(time.perf_counter_ns())
        obs = plant_observe()
        observations.append(obs)
        return obs

    plant_observe = _Timed(plant.observe, plant_ns)
    # instance attributes shadow the methods the episode calls
    plant.observe = observe
    plant.truth = _Timed(plant.truth, plant_ns)
    plant.apply = _Timed(plant.apply, plant_ns)
    plant.step = _Timed(plant.step, plant_ns)
    ctrl.step = _Timed(ctrl.step, ctrl_ns)
    episode = Episode(plant, ctrl, _Timed(Fig5Schedule(plant, hand, params), schedule_ns))
    gc.collect()
    episode.run(params.duration)
    end = time.perf_counter_ns()
    n = len(observations)
    # the plant's four calls of each cycle (the last cycle may stop before apply/step on a drop)
    per_cycle_plant = np.add.reduceat(np.asarray(plant_ns, float), np.arange(0, len(plant_ns), 4))
    return {
        "hand": hand,
        "pristine": pristine,
        "observations": observations,
        "commands": episode.log["q_target"],
        "phases": episode.log["phase"],
        "sim_time_s": episode.sim_time_s,
        "wall_time_s": episode.wall_time_s,
        "plant_cycle_ns": per_cycle_plant[:n],
        # each plant call's times (a drop's last cycle has no apply and step)
        "plant_call_ns": {
            call: np.asarray(plant_ns[k::4], float) for k, call in enumerate(PLANT_CALLS)
        },
        "schedule_ns": np.asarray(schedule_ns, float),
        "ctrl_cycle_ns": np.asarray(ctrl_ns, float),
        "cycle_ns": np.diff(np.append(np.asarray(starts, float), end)),
        "dropped": episode.dropped_at is not None,
    }


def _replay(run: dict, params: Fig5Params) -> dict:
    """Feed the recorded observations to a copy of the pristine controller, timing each step."""
    hand = run["hand"]
    ctrl = copy.deepcopy(run["pristine"], memo={id(hand): hand})
    ctrl.profile = True
    schedule = Fig5Schedule(_NoPlant(), hand, params)
    clock = time.perf_counter_ns
    step_ns, engaged, commands = [], [], []
    t0 = None
    gc.collect()
    for obs in run["observations"]:
        t0 = obs.t if t0 is None else t0
        schedule(obs.t - t0, obs, ctrl)
        start = clock()
        command = ctrl.step(obs)
        step_ns.append(clock() - start)
        engaged.append(int(np.count_nonzero(ctrl.estimator.valid & (ctrl.roles != 0))))
        commands.append(command.q_target)
    same = np.array_equal(np.array(commands), run["commands"])
    return {
        "step_ns": np.array(step_ns, float),
        "engaged": np.array(engaged),
        "phase_ns": {k: np.array(v, float) for k, v in ctrl.timing_ns.items()},
        "identical": bool(same),
    }


def _first_step_probe(import_s: float) -> None:
    """In a fresh process: time the first and later steps of a controller on a synthetic
    observation (four contacts on the pads, three passive, one active being handed off); print
    JSON.

    Pinocchio's kinematics and the force planner are called first, so that what is first-time
    for them is paid there; the controller's first step then adds the kernels' compilation (or
    their load from numba's cache) and little else.
    """
    from handctl.controller.control import LocalManipulationController
    from handctl.model.hand import shadow_hand
    from handctl.plant import Observation

    hand = shadow_hand()
    cfg = hand.configuration(hand.neutral())
    H = cfg.tip_transforms()
    n = -H[:, :3, 2]  # a direction per pad
    in_contact = np.array([f != "lf" for f in hand.finger_names])
    p = np.where(in_contact[:, None], H[:, :3, 3] + hand.tip_radii[:, None] * -n, np.nan)
    T = np.eye(4)
    T[:3, 3] = p[in_contact].mean(axis=0)

    def observation(t):
        return Observation(
            t=t,
            q=hand.neutral(),
            dq=np.zeros(hand.nv),
            fingers=tuple(hand.finger_names),
            in_contact=in_contact,
            p_world_contact=p,
            n_world_contact=np.where(in_contact[:, None], n, np.nan),
            f_normal=np.where(in_contact, 1.0, 0.0),
            T_world_object=T,
        )

    ctrl = LocalManipulationController(hand, 0.005)
    ctrl.reset(hand.neutral())
    ctrl.set_roles(passive=("th", "ff", "mf"), active="rf")
    ctrl.set_handoff("rf", 0.5)  # every kernel runs: the handoff's too
    rows = np.flatnonzero(in_contact)
    ctrl.cfg.update(hand.neutral())  # Pinocchio's and the planner's first calls
    ctrl.cfg.contact_jacobians(ctrl.cfg.tip_transforms()[rows, :3, 3], rows)
    ctrl.planner.plan(p[rows[:3]], ctrl.f_ext, check=False)
    ctrl._handoff_planner.plan(p[rows], ctrl.f_ext, check=False)

    clock = time.perf_counter
    t0, cpu0 = clock(), time.process_time()
    ctrl.set_target(T)
    ctrl.step(observation(0.0))
    first, first_cpu = clock() - t0, time.process_time() - cpu0
    steady = []
    for k in range(1, 201):
        t1 = clock()
        ctrl.step(observation(k * 0.005))
        steady.append(clock() - t1)
    print(
        json.dumps(
            {
                "import_s": import_s,
                "first_step_s": first,
                "first_step_cpu_s": first_cpu,
                "steady_step_s": steady,
            }
        )
    )


def _probe_in_subprocess(cache_dir: str) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    code = (
        "import time; t0 = time.perf_counter(); import handctl.controller.control; "
        "t = time.perf_counter() - t0; "
        f"from {__name__} import _first_step_probe; _first_step_probe(t)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def _compile_rows() -> list[Timing]:
    """The kernels' compile time: the first step with an empty numba cache, then with it warm."""
    with tempfile.TemporaryDirectory(prefix="handctl-numba-") as cache_dir:
        cold = _probe_in_subprocess(cache_dir)
        warm = _probe_in_subprocess(cache_dir)

    def one(name, seconds):
        return Timing(name, seconds * 1e6, seconds * 1e6, 1)

    return [
        one("kernels/first-step/cold-cache", cold["first_step_s"]),
        one("kernels/first-step/cold-cache/cpu", cold["first_step_cpu_s"]),
        one("kernels/first-step/warm-cache", warm["first_step_s"]),
        one("kernels/first-step/warm-cache/cpu", warm["first_step_cpu_s"]),
        one("kernels/import", warm["import_s"]),
        _timing("kernels/steady-step", np.asarray(warm["steady_step_s"]) * 1e9),
    ]


def add_arguments(parser) -> None:
    """The options of ``handctl bench cycle``."""
    parser.add_argument("--json", type=file_path, metavar="FILE", help="write the report to FILE")
    parser.add_argument(
        "--episodes", type=integer(1, 100), default=3, help="closed-loop Fig. 5 episodes"
    )
    parser.add_argument(
        "--replays", type=integer(1, 100), default=5, help="replays of the first episode's log"
    )
    parser.add_argument("--seed", type=seed, default=0, help="seed of the sensor noise")
    parser.add_argument(
        "--hands",
        type=_hand_list,
        default="shadow,allegro",
        help="the hands, comma-separated, each on Fig. 5 with its object (rows named by hand)",
    )
    parser.add_argument(
        "--no-compile-probe",
        action="store_true",
        help="skip the two subprocesses that time the kernels' compilation and cache load",
    )
    parser.add_argument("--coupled", action="store_true", help=COUPLED_HELP)
    parser.add_argument(
        "--gait-degrees",
        type=integer(0, 360),
        default=30,
        help="rotation asked of the demo's finger gait, whose budget is measured in its own "
        "closed loop (the first hand; 0: skip)",
    )


def _hand_list(text: str) -> tuple[str, ...]:
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    bad = [n for n in names if n not in HANDS]
    if not names or bad or len(set(names)) != len(names):
        raise argparse.ArgumentTypeError(
            f"hands must be distinct names of {', '.join(HANDS)}, comma-separated, got {text!r}"
        )
    return names


def run(argv: list[str] | None = None):
    """``handctl bench cycle`` with the options ``argv``."""
    return main(standalone("handctl bench cycle", __doc__, add_arguments).parse_args(argv))


def cat_phase(phase: str, replays: list[dict], mask_of) -> np.ndarray:
    """One phase's times [ns] over the replays' cycles that ``mask_of`` selects."""
    return np.concatenate([r["phase_ns"][phase][mask_of(r)] for r in replays])


def _hand_rows(name: str, args, params: Fig5Params):
    """The rows, ratios and closed-loop figures of one hand (row names start with ``name/``)."""
    runs = [
        _closed_loop(args.seed, params, hand_name=name, coupled=args.coupled)
        for _ in range(max(1, args.episodes))
    ]
    first = runs[0]
    replays = [_replay(first, params) for _ in range(max(1, args.replays))]
    if not all(r["identical"] for r in replays):
        print(
            f"warning: a {name} replay's commands differ from the closed loop's (state not "
            "reproduced)"
        )

    def cat(key, mask_of=None):
        return np.concatenate([r[key] if mask_of is None else r[key][mask_of(r)] for r in replays])

    four = lambda r: r["engaged"] == 4  # noqa: E731
    phases = first["phases"]
    results = [_timing(f"{name}/cycle/4-contacts", cat("step_ns", four))]
    for phase in PHASES:
        samples = np.concatenate([r["phase_ns"][phase][four(r)] for r in replays])
        results.append(_timing(f"{name}/cycle/phase/{phase}", samples))
    for phase in FIG5_PHASES:
        samples = cat("step_ns", lambda r, phase=phase: phases == phase)
        if samples.size:
            results.append(_timing(f"{name}/cycle/fig5/{phase}", samples))
    results.append(_timing(f"{name}/cycle/all", cat("step_ns")))
    kinematics_us = float(np.median(cat_phase("kinematics", replays, four))) * 1e-3

    cycle = np.concatenate([r["cycle_ns"] for r in runs])
    plant = np.concatenate([r["plant_cycle_ns"] for r in runs])
    ctrl = np.concatenate([r["ctrl_cycle_ns"] for r in runs])
    rest = np.concatenate([r["cycle_ns"] - r["plant_cycle_ns"] - r["ctrl_cycle_ns"] for r in runs])
    schedule = np.concatenate([r["schedule_ns"] for r in runs])
    results += [
        _timing(f"{name}/closed-loop/cycle", cycle),
        _timing(f"{name}/closed-loop/plant", plant),
        *(
            _timing(
                f"{name}/closed-loop/plant/{call}",
                np.concatenate([r["plant_call_ns"][call] for r in runs]),
            )
            for call in PLANT_CALLS
        ),
        _timing(f"{name}/closed-loop/controller", ctrl),
        _timing(f"{name}/closed-loop/schedule+logging", rest),
        _timing(f"{name}/closed-loop/schedule", schedule),
        _timing(f"{name}/closed-loop/logging+loop", rest - schedule),
    ]
    sim = np.array([r["sim_time_s"] for r in runs])
    wall = np.array([r["wall_time_s"] for r in runs])
    plant_s = np.array([r["plant_cycle_ns"].sum() * 1e-9 for r in runs])
    ctrl_s = np.array([r["ctrl_cycle_ns"].sum() * 1e-9 for r in runs])
    rtf = sim / wall
    median_cycle = results[0].median_us
    ratios = {
        "closed-loop realtime factor": float(np.median(rtf)),
        "plant-only realtime factor": float(np.median(sim / plant_s)),
        "plant share of closed loop": float(np.median(plant_s / wall)),
        "controller share of closed loop": float(np.median(ctrl_s / wall)),
        # issue 24: closed loop >= 0.8x plant-only, i.e. the controller, the schedule and the
        # logging at most a quarter of the plant's time; the two parts of that quarter
        "closed loop / plant-only realtime factor": float(np.median(rtf / (sim / plant_s))),
        "controller / plant (closed loop)": float(np.median(ctrl_s / plant_s)),
        "schedule+logging / plant (closed loop)": float(
            np.median((wall - plant_s - ctrl_s) / plant_s)
        ),
        # bench sim's observe/step, here in the loop (the controller's steps between evict caches)
        "observe / step (closed loop)": float(
            np.median(np.concatenate([r["plant_call_ns"]["observe"] for r in runs]))
            / np.median(np.concatenate([r["plant_call_ns"]["step"] for r in runs]))
        ),
        "cycle 4-contacts / target": median_cycle / TARGET_CYCLE_US,
        "cycle 4-contacts / kinematics phase": median_cycle / kinematics_us,
    }
    closed_loop = {
        "control_dt_s": float(first["pristine"].dt),
        "cycles": len(first["observations"]),
        "sim_time_s": sim.tolist(),
        "wall_time_s": wall.tolist(),
        "realtime_factor": rtf.tolist(),
        "plant_time_s": plant_s.tolist(),
        "controller_time_s": ctrl_s.tolist(),
        "dropped": [r["dropped"] for r in runs],
        "replay_identical": all(r["identical"] for r in replays),
    }
    return results, ratios, closed_loop


def _gait_budget(seed: int, degrees: int, coupled: bool) -> dict:
    """The demo's finger gait (``handctl demo``'s setup and parameters) asked for ``degrees``:
    its planner (the schedule), the controller and the plant timed in place in one closed loop
    (:meth:`handctl.run.episode.Episode.timing`), and how far it turned."""
    from handctl.benchmarks.exp_demo import demo_setup, run_demo
    from handctl.planning.gait import GaitParams

    s = run_demo(seed, float(degrees), demo_setup(coupled=coupled), GaitParams())
    return {
        **s["timing"],
        "degrees_asked": degrees,
        "rotation_deg": float(np.rad2deg(s["rotation_rad"])),
        "sim_time_s": s["sim_time_s"],
        "gait_end": s["gait_end"],
    }


def main(args):
    params = Fig5Params()
    results, ratios, closed_loops = [], {}, {}
    for name in args.hands:
        rows, hand_ratios, closed_loops[name] = _hand_rows(name, args, params)
        results += rows
        # the Shadow's ratios keep their names (the issue-12 targets); other hands' are prefixed
        prefix = "" if name == args.hands[0] else f"{name} "
        ratios.update({prefix + k: v for k, v in hand_ratios.items()})
    first_hand = args.hands[0]
    median_cycle = results[0].median_us
    closed_loop = dict(closed_loops[first_hand])
    closed_loop["hands"] = closed_loops
    if args.gait_degrees and first_hand == "shadow":
        closed_loop["gait"] = gait = _gait_budget(args.seed, args.gait_degrees, args.coupled)
        ratios["gait: (schedule + controller) / plant"] = gait["schedule_and_controller_per_plant"]
        ratios["gait: schedule / plant"] = gait["schedule_s"] / gait["plant_s"]
        ratios["gait: controller / plant"] = gait["controller_s"] / gait["plant_s"]
    if not args.no_compile_probe:
        results += _compile_rows()
    data = report(
        "cycle",
        results,
        ratios,
        target={
            f"{first_hand}/cycle/4-contacts": TARGET_CYCLE_US,
            "closed-loop realtime factor": TARGET_REALTIME_FACTOR,
        },
        closed_loop=closed_loop,
        seed=args.seed,
    )
    print_table(results, ratios)
    if "gait" in closed_loop:
        g = closed_loop["gait"]
        print(
            f"gait ({g['rotation_deg']:.1f} deg of {g['degrees_asked']}, {g['sim_time_s']:.1f} s "
            f"simulated): schedule {g['schedule_s']:.2f} s + controller {g['controller_s']:.2f} s "
            f"= {g['schedule_and_controller_per_plant']:.2f}x the plant's {g['plant_s']:.2f} s "
            "(target < 1)"
        )
    print(
        f"targets ({first_hand}): cycle median {median_cycle:.1f} us (<= {TARGET_CYCLE_US:.0f}), "
        "closed loop "
        f"{ratios['closed-loop realtime factor']:.1f}x real time (>= {TARGET_REALTIME_FACTOR:.0f})"
        f"; replay identical: {closed_loop['replay_identical']}"
    )
    if args.json:
        write_json(data, args.json)
    return data


if __name__ == "__main__":
    run()
