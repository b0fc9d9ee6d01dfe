"""The closed loop of a controller and any :class:`~handctl.plant.Plant`; its log and run folder.

The loop runs at the plant's control period. Every cycle: observe, let the scenario's schedule set
roles and targets, run the controller, apply the command, step the plant, and log what the
controller decided next to what the plant's ground truth says (truth is logged, never fed back).

A run folder (DESIGN.md): ``summary.json`` (the figures), PNG plots and ``log.npz`` (one row per
cycle); it is written under a temporary name and renamed when complete.
"""

from __future__ import annotations

import contextlib
import json
import logging
import shutil
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from handctl.controller.control import LocalManipulationController
from handctl.errors import ExperimentError
from handctl.plant import Observation, Plant
from handctl.run.outputs import writing

_log = logging.getLogger(__name__)

#: Immutable scalars a column keeps as they are (``np.array`` of a list of them equals that of
#: their 0-d copies: same values, same dtype).
_SCALARS = frozenset((float, int, bool, str, np.float64, np.int64, np.bool_))


class CycleLog:
    """Per-cycle records, column-wise: ``log.add(name=value, ...)`` each cycle, then arrays()."""

    def __init__(self) -> None:
        self._columns: dict[str, list[Any]] = {}

    def add(self, **values: Any) -> None:
        columns = self._columns
        for key, value in values.items():
            column = columns.get(key)
            if column is None:
                column = columns[key] = []
            kind = type(value)
            if kind in _SCALARS:
                column.append(value)  # immutable: np.array() of the column gives the same array
            elif kind is np.ndarray:
                column.append(value.copy())  # what np.array(value) gives, without its parsing
            else:
                column.append(np.array(value, copy=True))

    def __len__(self) -> int:
        return max((len(v) for v in self._columns.values()), default=0)

    def __getitem__(self, key: str) -> np.ndarray:
        return np.array(self._columns[key])

    def __contains__(self, key: object) -> bool:
        return key in self._columns

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.array(v) for k, v in self._columns.items()}

    def save(self, path: Path) -> None:
        arrays: dict[str, Any] = self.arrays()  # Any: numpy's stub takes a column for a keyword
        np.savez_compressed(path, **arrays)


Schedule = Callable[[float, Observation, LocalManipulationController], str]


class Episode:
    """A closed loop of ``controller`` and ``plant``.

    schedule: called every cycle with (time since start [s], observation, controller); it sets
        roles, targets and velocities on the controller and returns the phase name it is in.
    """

    def __init__(self, plant: Plant, controller: LocalManipulationController, schedule: Schedule):
        if tuple(plant.joint_names) != tuple(controller.hand.joint_names):
            raise ExperimentError(
                "plant and controller disagree on the joint order: "
                f"{plant.joint_names} vs {controller.hand.joint_names}"
            )
        if tuple(plant.fingers) != tuple(controller.hand.finger_names):
            raise ExperimentError(
                f"plant fingers {plant.fingers} differ from the hand's "
                f"{controller.hand.finger_names}"
            )
        self.plant = plant
        self.controller = controller
        self.schedule = schedule
        self.log = CycleLog()
        self.t0: float | None = None
        self.wall_time_s = 0.0
        self.sim_time_s = 0.0
        #: wall time [ns] of the loop's three parts, measured in place: the plant's calls
        #: (observe, truth, apply, step), ``controller.step`` and the schedule's call
        self.time_ns = {"plant": 0, "controller": 0, "schedule": 0}
        self.dropped_at: float | None = None

    def run(self, duration: float, progress: Callable[[float], None] | None = None) -> CycleLog:
        """Run for ``duration`` [s] of plant time (stops early when the object is dropped)."""
        plant, ctrl = self.plant, self.controller
        n = int(round(duration / plant.control_dt))
        wall0 = time.perf_counter()
        clock = time.perf_counter_ns
        ns_plant = ns_ctrl = ns_schedule = 0
        for _ in range(n):
            c0 = clock()
            obs = plant.observe()
            truth = plant.truth()  # the same instant (a simulator caches what observe computed)
            c1 = clock()
            if self.t0 is None:
                self.t0 = obs.t
            t = obs.t - self.t0
            phase = self.schedule(t, obs, ctrl)
            c2 = clock()
            command = ctrl.step(obs)
            c3 = clock()
            ns_plant += c1 - c0
            ns_schedule += c2 - c1
            ns_ctrl += c3 - c2
            rec = ctrl.last_record
            self.log.add(
                t=t,
                phase=phase,
                q=obs.q,
                q_target=command.q_target,
                in_contact=obs.in_contact,
                f_measured_raw=obs.f_normal,
                f_measured=ctrl.estimator.force,
                f_desired=ctrl.f_desired,
                valid=ctrl.estimator.valid,
                roles=ctrl.roles,
                p_world_contact=ctrl.estimator.p_world,
                n_world_contact=ctrl.estimator.n_world,
                T_estimate=ctrl.T_object if ctrl.T_object is not None else np.eye(4),
                T_target=ctrl.T_target if ctrl.T_target is not None else np.eye(4),
                T_true=truth.T_world_object,
                true_in_contact=truth.in_contact,
                true_contact_force=truth.f_world_contact,
                other_contacts=truth.other_contacts,
                dropped=truth.dropped,
                plan_status=rec.plan_status if rec is not None else "none",
            )
            if progress is not None:
                progress(t)
            if truth.dropped:
                self.dropped_at = t
                break
            c4 = clock()
            plant.apply(command)
            plant.step()
            ns_plant += clock() - c4
        self.wall_time_s += time.perf_counter() - wall0
        for key, ns in (("plant", ns_plant), ("controller", ns_ctrl), ("schedule", ns_schedule)):
            self.time_ns[key] += ns
        self.sim_time_s = float(self.log["t"][-1] + plant.control_dt) if len(self.log) else 0.0
        return self.log

    def timing(self) -> dict[str, float | None]:
        """The loop's parts' wall times [s] so far (``plant_s``, ``controller_s``,
        ``schedule_s``) and the ratio the gait's budget is judged by,
        ``schedule_and_controller_per_plant``: (schedule + controller) / plant, measured in
        place in the same run (the schedule is where a planner such as the finger gait runs).
        Wall times on this machine: a figure to compare within one run, not a control input."""
        plant, ctrl, sched = (self.time_ns[k] * 1e-9 for k in ("plant", "controller", "schedule"))
        return {
            "plant_s": plant,
            "controller_s": ctrl,
            "schedule_s": sched,
            "schedule_and_controller_per_plant": (sched + ctrl) / plant if plant > 0 else None,
        }


@contextlib.contextmanager
def run_folder(out: str | Path) -> Iterator[Path]:
    """Yield a temporary folder next to ``out``; rename it to ``out`` when the block completes.

    An existing ``out`` is replaced only by a completed run, and only if it is a run folder
    (:func:`check_run_folder`). A write that fails, in the block or in the rename, is an
    OutputError naming ``out``.
    """
    out = check_run_folder(out)
    tmp = out.with_name(out.name + ".partial")
    with writing(out):
        out.parent.mkdir(parents=True, exist_ok=True)
        if tmp.exists():
            shutil.rmtree(tmp)
        tmp.mkdir()
        yield tmp
        if out.exists():
            _log.info("replacing the run folder %s", out)
            shutil.rmtree(out)
        tmp.rename(out)
    _log.info("wrote the run folder %s", out)


def check_run_folder(out: str | Path) -> Path:
    """``out`` as a Path if a run may be written there: a new folder, an empty one, or a run
    folder written before (it holds ``summary.json``, or its subfolders do), which the new run
    replaces; else an ExperimentError (a file, ``.``, ``/``, a folder of other things)."""
    out = Path(out)
    if not out.name or out.name in (".", ".."):
        raise ExperimentError(f"a run folder needs a name of its own, got {str(out)!r}")
    if out.exists():
        if not out.is_dir():
            raise ExperimentError(f"{str(out)!r} exists and is not a folder")
        try:
            entries = list(out.iterdir())
            ours = (out / "summary.json").is_file() or any(
                (e / "summary.json").is_file() for e in entries if e.is_dir()
            )
        except OSError as exc:  # a folder we may not look into (in /proc, say)
            raise ExperimentError(f"{str(out)!r} cannot be read ({exc.strerror})") from None
        if entries and not ours:
            raise ExperimentError(
                f"{str(out)!r} is a folder of other things (no summary.json): a run replaces "
                "its folder, choose a new one"
            )
    return out


def write_summary(folder: Path, summary: dict[str, Any]) -> Path:
    """``folder/summary.json``: ``summary`` and, under ``provenance``, what the run needs to be
    reproduced (:func:`handctl.run.provenance.numerical_stack`: versions, BLAS kernel, CPU)."""
    from handctl.run.provenance import numerical_stack

    summary = {**summary, "provenance": numerical_stack()}
    path = folder / "summary.json"
    path.write_text(json.dumps(_jsonable(summary), indent=2) + "\n")
    return path


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, np.generic):
        return x.item()
    return x
