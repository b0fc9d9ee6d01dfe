"""Sweeps: one trial function over a grid of conditions x seeds, in parallel, resumable.

``run_sweep(trial, conditions, seeds, out_dir)`` runs ``trial(condition_params, seed) -> dict``
once per (condition, seed) in worker processes (joblib by default; Ray for sweeps that outgrow
one machine) and appends each finished trial at once, as one JSON line, to
``out_dir/results.jsonl``::

    {"condition": "noise_x2", "params": {...}, "seed": 7, "result": {...}, "error": null,
     "wall_time_s": 41.2, "worker": "host:pid", "finished_at": "2026-12-13T16:02:11Z"}

The file is the sweep's only state. A killed sweep loses only the trials that were running; a
rerun with the same ``out_dir`` reads the file and skips every (condition name, seed) in it
(a partially written last line, left by a kill mid-write, is dropped and its trial redone). A
trial that raised is recorded with ``result: null`` and the traceback in ``error``, and counts
as a failure; ``retry_errors=True`` runs such trials again (the summary then uses the newest
record). The condition *name* is the key, so a name must keep its parameters: a rerun whose
grid gives a recorded name different parameters is refused.

At the end the summary (per condition: trials, successes, success rate with its 95 % Wilson
interval, errors, missing trials, median wall time; success means ``result["success"] is
True``) is written to ``summary.md`` (Markdown), ``summary.json`` and ``success_rate.png``.

``trial`` is a callable or a dotted path ``"module:function"``; a path is imported in each
worker, which is what a worker process on another machine needs. :data:`GRIDS` holds the named
condition grids of the robustness campaign (issue 8) as plain parameter dicts; the trial
function decides how to build a plant from them (see :data:`BASELINE` for the vocabulary).
"""

from __future__ import annotations

import contextlib
import copy
import importlib
import json
import logging
import math
import os
import socket
import sys
import time
import traceback
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from handctl.errors import ExperimentError
from handctl.run.outputs import writing

_log = logging.getLogger(__name__)

__all__ = [
    "BACKENDS",
    "BASELINE",
    "GRIDS",
    "RESULTS_FILE",
    "DEFAULT_TRIAL",
    "grid",
    "load_results",
    "resolve_trial",
    "run_sweep",
    "summarise",
    "wilson_interval",
]

RESULTS_FILE = "results.jsonl"
BACKENDS = ("joblib", "ray", "serial")
#: the trial ``handctl sweep`` runs unless told otherwise
DEFAULT_TRIAL = "handctl.benchmarks.trials:gait_trial"

TrialFn = Callable[[dict, int], dict]


# --------------------------------------------------------------------------------------------
# condition grids of the robustness campaign (issue 8)

#: The reference condition: the paper's sphere (5 cm, 50 g, friction 1) at the paper's noise.
#: Vocabulary (the fields of ``handctl.benchmarks.harness.Setup``): ``shape`` ("sphere",
#: "ellipsoid", "cylinder", "superquadric"); ``diameter`` [m] (sphere diameter, the short axes,
#: the superquadric's edge); ``length`` [m] (long axis, ignored for a sphere); ``exponent``
#: (the superquadric's, only in conditions that have one); ``mass`` [kg]; ``friction`` [-];
#: ``noise``: factor on the paper's sensor noise (0 = none); ``faults``: keyword arguments of
#: ``handctl.sim.sensing.SensingFaults``, with each dropout a dict ``{"finger", "t_start",
#: "t_end"}`` [s of plant time]; ``link_scale_error``: the plant's finger phalanx lengths are
#: (1 + this) times the controller's URDF [-].
BASELINE: dict = {
    "shape": "sphere",
    "diameter": 0.05,
    "length": 0.06,
    "mass": 0.05,
    "friction": 1.0,
    "noise": 1.0,
    "faults": {},
    "link_scale_error": 0.0,
}

#: Where a dropout window starts [s of plant time]: mid-rotation of the Fig. 5 schedule
#: (rotation 2.2-3.2 s), a finger that is holding.
DROPOUT_START = 2.5
DROPOUT_FINGER = "ff"


def _condition(**changes) -> dict:
    params = copy.deepcopy(BASELINE)
    params.update(changes)
    return params


def _dropout(duration: float) -> dict:
    window = {"finger": DROPOUT_FINGER, "t_start": DROPOUT_START}
    window["t_end"] = round(DROPOUT_START + duration, 6)
    return {"dropouts": [window]}


#: every named condition; a name means the same parameters in every grid (the results key)
CONDITIONS: dict[str, dict] = {
    "paper": _condition(),
    "noise_x0": _condition(noise=0.0),
    "noise_x2": _condition(noise=2.0),
    "noise_x3": _condition(noise=3.0),
    "mass_-50%": _condition(mass=0.025),
    "mass_+100%": _condition(mass=0.10),
    "mass_20g": _condition(mass=0.02),
    "mass_200g": _condition(mass=0.20),
    "mu_0.3": _condition(friction=0.3),
    "mu_0.5": _condition(friction=0.5),
    "mu_0.7": _condition(friction=0.7),
    "sphere_d35": _condition(diameter=0.035),
    "sphere_d40": _condition(diameter=0.04),
    "sphere_d60": _condition(diameter=0.06),
    "sphere_d70": _condition(diameter=0.07),
    "ellipsoid": _condition(shape="ellipsoid", diameter=0.05, length=0.06),
    # lying on its side, its axis across the fingers (the hand's x): F, M, R on its curved side
    "cylinder": _condition(shape="cylinder", diameter=0.05, length=0.06),
    # lying on its side, its axis along the fingers (the hand's z): the thumb and the fingers
    # on its end faces
    "cylinder_along": _condition(shape="cylinder", diameter=0.05, length=0.06, long_axis="z"),
    # a superquadric |x/a|^4 + |y/a|^4 + |z/a|^4 = 1 of edge 2a = 4 cm (bounding sphere 5.3 cm),
    # turned 45 deg about the hand's x axis: an edge towards the palm, the fingers on two faces
    "rounded_cube": _condition(
        shape="superquadric", diameter=0.04, exponent=4.0, object_rotation=[math.pi / 4, 0, 0]
    ),
    # the same cube with its faces along the hand's axes: F and the thumb on its rounded edges
    "rounded_cube_faces": _condition(shape="superquadric", diameter=0.04, exponent=4.0),
    "dropout_20ms": _condition(faults=_dropout(0.020)),
    "dropout_50ms": _condition(faults=_dropout(0.050)),
    "dropout_100ms": _condition(faults=_dropout(0.100)),
    "dropout_random_5%": _condition(faults={"dropout_rate": 0.05}),
    "spikes_2N": _condition(faults={"spike_rate": 0.01, "spike_magnitude": 2.0}),
    "spikes_5N": _condition(faults={"spike_rate": 0.01, "spike_magnitude": 5.0}),
    "bias_1mm_x": _condition(faults={"position_bias": [0.001, 0.0, 0.0]}),
    "bias_1mm_z": _condition(faults={"position_bias": [0.0, 0.0, 0.001]}),
    # the phalanx offsets are 24-45 mm: 3 % is 0.7-1.4 mm a link, 5 % 1.2-2.3 mm (4.7 mm over
    # the first finger's three links)
    "links_+3%": _condition(link_scale_error=0.03),
    "links_+5%": _condition(link_scale_error=0.05),
    "links_-5%": _condition(link_scale_error=-0.05),
    # the finger gait (handctl.benchmarks.trials:gait_trial): goal rotation [deg], axis (hand)
    "gait360_paper": _condition(degrees=360.0),
    "gait360_noise_x2": _condition(noise=2.0, degrees=360.0),
    "gait180_ellipsoid": _condition(shape="ellipsoid", diameter=0.05, length=0.06, degrees=180.0),
    "gait180_sphere_d60": _condition(diameter=0.06, degrees=180.0),
    "gait180_axis_y": _condition(degrees=180.0, axis="y"),
    "gait180_axis_z": _condition(degrees=180.0, axis="z"),
    # the Shadow Hand as it is built (J1 follows J2, 18 actuated finger joints): Fig. 5 and
    # the gait in coupled mode (the key is absent from the uncoupled conditions)
    "coupled": _condition(coupled=True),
    "gait360_paper_coupled": _condition(degrees=360.0, coupled=True),
    "gait360_noise_x2_coupled": _condition(noise=2.0, degrees=360.0, coupled=True),
    # Fig. 5's rotation of 10 degrees instead of 5, about the hand's x, y, z axes (fig5_trial)
    "rot10_x": _condition(degrees=10.0, axis="x"),
    "rot10_y": _condition(degrees=10.0, axis="y"),
    "rot10_z": _condition(degrees=10.0, axis="z"),
}

_GRID_NAMES: dict[str, tuple[str, ...]] = {
    "noise": ("noise_x0", "paper", "noise_x2", "noise_x3"),
    "mass": ("mass_20g", "mass_-50%", "paper", "mass_+100%", "mass_200g"),
    "friction": ("mu_0.3", "mu_0.5", "mu_0.7", "paper"),
    "size": ("sphere_d35", "sphere_d40", "paper", "sphere_d60", "sphere_d70"),
    "shape": (
        "paper",
        "ellipsoid",
        "cylinder",
        "cylinder_along",
        "rounded_cube",
        "rounded_cube_faces",
    ),
    "dropout": ("paper", "dropout_20ms", "dropout_50ms", "dropout_100ms", "dropout_random_5%"),
    "spikes": ("paper", "spikes_2N", "spikes_5N"),
    "bias": ("paper", "bias_1mm_x", "bias_1mm_z"),
    "mismatch": ("paper", "links_+3%", "links_+5%", "links_-5%"),
    "smoke": ("paper", "noise_x2"),
    # issue 16: the objects, sizes, masses and frictions nobody tuned for
    "objects": (
        "sphere_d35",
        "sphere_d40",
        "paper",
        "sphere_d60",
        "sphere_d70",
        "ellipsoid",
        "cylinder",
        "cylinder_along",
        "rounded_cube",
        "rounded_cube_faces",
        "mass_20g",
        "mass_-50%",
        "mass_+100%",
        "mass_200g",
        "mu_0.3",
        "mu_0.5",
        "mu_0.7",
    ),
}
_GRID_NAMES["campaign"] = tuple(dict.fromkeys(n for g in _GRID_NAMES.values() for n in g))
# the gait's grids (not in the local controller's campaign)
_GRID_NAMES["gait360"] = ("gait360_paper", "gait360_noise_x2")
_GRID_NAMES["gait180"] = (
    "gait180_ellipsoid",
    "gait180_sphere_d60",
    "gait180_axis_y",
    "gait180_axis_z",
)
#: coupled mode beside the default: Fig. 5 (``fig5_trial``) and the 360 degree gait
#: (``gait_trial``)
_GRID_NAMES["coupled"] = ("paper", "coupled")
_GRID_NAMES["gait360_coupled"] = (
    "gait360_paper_coupled",
    "gait360_paper",
    "gait360_noise_x2_coupled",
    "gait360_noise_x2",
)
#: Fig. 5's accuracy at 5 degrees about x and 10 about x, y, z (``fig5_trial``; not in
#: ``campaign``)
_GRID_NAMES["accuracy"] = ("paper", "rot10_x", "rot10_y", "rot10_z")
#: Fig. 5 as the paper has it alone (5 cm sphere, 5 degrees about x; ``fig5_trial``)
_GRID_NAMES["fig5"] = ("paper",)
#: issue 25's four short conditions beside held ones that share their levers (the slip
#: answer's noise, grip and force limit; ``fig5_trial``; a part of ``campaign``)
_GRID_NAMES["issue25"] = (
    "noise_x3",
    "mass_200g",
    "mu_0.3",
    "cylinder",
    "paper",
    "noise_x2",
    "mass_+100%",
    "mu_0.7",
    "cylinder_along",
    "spikes_5N",
)

#: named grids: grid name -> {condition name: parameters}. ``campaign`` is every condition;
#: ``selftest`` drives :func:`_selftest_trial` (for trying the machinery in seconds).
GRIDS: dict[str, dict[str, dict]] = {
    name: {c: CONDITIONS[c] for c in names} for name, names in _GRID_NAMES.items()
}
GRIDS["selftest"] = {"fast": {"sleep": 0.05}, "slow": {"sleep": 0.2, "scale": 2}}


def grid(name: str) -> dict[str, dict]:
    """A copy of the named grid (see :data:`GRIDS`)."""
    if name not in GRIDS:
        raise ExperimentError(f"unknown grid {name!r}; grids: {', '.join(GRIDS)}")
    return copy.deepcopy(GRIDS[name])


# --------------------------------------------------------------------------------------------
# trials


def resolve_trial(path: str) -> TrialFn:
    """The function of a dotted path ``"package.module:function"``."""
    if not isinstance(path, str) or path.count(":") != 1:
        raise ExperimentError(
            f"a trial path must look like 'package.module:function', got {path!r}"
        )
    module_name, attr = path.split(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ExperimentError(f"cannot import the trial module {module_name!r}: {exc}") from exc
    fn = getattr(module, attr, None)
    if not callable(fn):
        raise ExperimentError(f"{module_name} has no function {attr!r} (trial {path!r})")
    return fn


_RESOLVED: dict[str, TrialFn] = {}


def _execute(trial: str | TrialFn, condition: str, params: dict, seed: int) -> dict:
    """Run one trial (in a worker) and return its record; an exception is recorded, not raised."""
    t0 = time.perf_counter()
    result, error = None, None
    try:
        if isinstance(trial, str):
            fn = _RESOLVED.get(trial)
            if fn is None:
                fn = _RESOLVED[trial] = resolve_trial(trial)
        else:
            fn = trial
        out = fn(copy.deepcopy(params), seed)
        if not isinstance(out, Mapping):
            raise ExperimentError(f"the trial returned a {type(out).__name__}, not a dict")
        result = _jsonable(dict(out))
        json.dumps(result)  # fail here, in the record, not in the writer
    except Exception:  # noqa: BLE001 - a trial's failure is data
        result, error = None, traceback.format_exc()
    return {
        "condition": condition,
        "params": params,
        "seed": seed,
        "result": result,
        "error": error,
        "wall_time_s": time.perf_counter() - t0,
        "worker": f"{socket.gethostname()}:{os.getpid()}",
        "finished_at": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
    }


def _selftest_trial(condition: dict, seed: int) -> dict:
    """A trial for testing the sweep machinery: deterministic in the seed, takes ``sleep`` [s].

    condition: ``sleep`` [s] (default 0.2), ``scale`` (default 1), ``executions_file`` (a path
    this trial appends ``"<name> <seed>"`` to when it starts, to count executions; the name is
    ``condition["name"]`` or "?"), ``fail_seeds`` (seeds that raise), ``qp`` (solve with OSQP
    a small QP whose optimum is inside its bounds, where OSQP prints "Polishing not needed",
    and record the objective: checks that nothing reaches the terminal from a worker).
    """
    log = condition.get("executions_file")
    if log:
        with open(log, "a") as f:
            f.write(f"{condition.get('name', '?')} {seed}\n")
    time.sleep(float(condition.get("sleep", 0.2)))
    if seed in condition.get("fail_seeds", ()):
        raise RuntimeError(f"selftest trial fails on seed {seed} by request")
    value = (seed * seed) % 7 * float(condition.get("scale", 1.0))
    out = {"success": seed % 3 != 0, "value": value, "seed_seen": seed}
    if condition.get("qp"):
        from handctl import forces

        c = np.array([1.0, -0.5]) * (1 + seed)
        problem = forces.QPProblem(
            np.eye(2), c, None, None, None, None, -1e3 * np.ones(2), 1e3 * np.ones(2), "selftest"
        )
        out["qp_x"] = forces.solve(problem, "osqp").x.round(9).tolist()  # -c
    return out


# --------------------------------------------------------------------------------------------
# the results file


def _key(condition: str, seed: int) -> tuple[str, int]:
    return (condition, int(seed))


def load_results(path: str | Path, repair: bool = False) -> list[dict]:
    """The records of a results file, in file order.

    Blank lines are skipped. A last line without its newline (a write cut off by a kill) is
    ignored, and with ``repair=True`` cut from the file so the next record starts on a line of
    its own. Any other line that is not a JSON record raises an :class:`ExperimentError`.
    """
    path = Path(path)
    if not path.is_file():
        return []
    data = path.read_bytes()
    complete = data if data.endswith(b"\n") or not data else data[: data.rfind(b"\n") + 1]
    if repair and len(complete) != len(data):
        with open(path, "r+b") as f:
            f.truncate(len(complete))
    records = []
    for number, line in enumerate(complete.decode("utf-8", "replace").splitlines(), 1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
        except json.JSONDecodeError as exc:
            raise ExperimentError(f"{path}:{number} is not a JSON record ({exc})") from exc
        if not (isinstance(record, dict) and "condition" in record and "seed" in record):
            raise ExperimentError(f"{path}:{number} is not a trial record: {line[:80]!r}")
        records.append(record)
    return records


class _ResultsWriter:
    """Appends records to the results file, one line each, flushed and fsynced at once."""

    def __init__(self, path: Path):
        self.path = path
        with writing(path):
            self._f = open(path, "a", encoding="utf-8")  # noqa: SIM115 - closed in close()

    def write(self, record: dict) -> None:
        line = json.dumps(record, sort_keys=True) + "\n"
        with writing(self.path):
            self._f.write(line)
            self._f.flush()
            os.fsync(self._f.fileno())

    def close(self) -> None:
        self._f.close()


@contextlib.contextmanager
def _exclusive(out_dir: Path) -> Iterator[None]:
    """Refuse a second sweep writing the same folder at the same time (POSIX flock)."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX: no lock
        yield
        return
    lock_path = out_dir / ".sweep.lock"
    with writing(lock_path):
        lock = open(lock_path, "w")  # noqa: SIM115 - closed by the with below
    with lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise ExperimentError(f"another sweep is writing {out_dir}") from None
        yield


# --------------------------------------------------------------------------------------------
# the sweep


def run_sweep(
    trial: str | TrialFn,
    conditions: Mapping[str, Mapping],
    seeds: Sequence[int],
    out_dir: str | Path,
    n_jobs: int = 2,
    backend: str = "joblib",
    *,
    retry_errors: bool = False,
    progress: bool = True,
    echo: bool = True,
    plot: bool = True,
) -> dict:
    """Run ``trial`` over ``conditions`` x ``seeds``, resuming what ``out_dir`` already holds.

    trial: ``"module:function"`` (imported in each worker) or a callable, called as
        ``trial(condition_params: dict, seed: int) -> dict``; ``result["success"] is True``
        counts as a success.
    conditions: condition name -> parameters (JSON-able); the names key the results.
    seeds: the seeds (integers >= 0) every condition runs with.
    out_dir: folder of ``results.jsonl``, ``summary.md``, ``summary.json``, ``success_rate.png``
        and ``sweep.json`` (what was asked); created if missing.
    n_jobs: parallel trials (joblib: processes, -1 = one per CPU; ray: tasks in flight, -1 =
        all at once, the cluster schedules them).
    backend: ``"joblib"`` (local processes), ``"ray"`` (``ray.init()`` joins ``$RAY_ADDRESS``
        or starts a local Ray) or ``"serial"`` (this process, e.g. to debug a trial).
    retry_errors: run again the trials whose record is an error.
    progress: show a tqdm progress bar. echo: print the summary table. plot: write the PNG.

    Returns the summary (what ``summary.json`` holds).
    """
    conditions = _check_conditions(conditions)
    seeds = _check_seeds(seeds)
    n_jobs = _check_jobs(n_jobs)
    if backend not in BACKENDS:
        raise ExperimentError(f"unknown backend {backend!r}; valid: {', '.join(BACKENDS)}")
    if isinstance(trial, str):
        resolve_trial(trial)  # fail here, not in every worker
    elif not callable(trial):
        raise ExperimentError(
            f"trial must be a 'module:function' path or a callable, got {trial!r}"
        )
    out = Path(out_dir)
    with writing(out):
        out.mkdir(parents=True, exist_ok=True)
    path = out / RESULTS_FILE
    with _exclusive(out):
        records = load_results(path, repair=True)
        _check_params_unchanged(records, conditions, path)
        todo = _pending(records, conditions, seeds, retry_errors)
        total = len(conditions) * len(seeds)
        _log.info(
            "sweep: %d of %d trials to run (%d recorded in %s), backend %s, jobs %d",
            len(todo),
            total,
            total - len(todo),
            path,
            backend,
            n_jobs,
        )
        _write_json(out / "sweep.json", _manifest(trial, conditions, seeds, n_jobs, backend))
        writer = _ResultsWriter(path)
        bar = _progress_bar(total, total - len(todo), progress)
        errors = 0
        try:
            for record in _run(backend, trial, todo, n_jobs):
                writer.write(record)
                errors += record["error"] is not None
                bar.update(1)
                if errors:
                    bar.set_postfix(errors=errors)
        except KeyboardInterrupt:
            bar.close()
            done = total - len(_pending(load_results(path), conditions, seeds, retry_errors))
            print(
                f"sweep interrupted: {done} of {total} trials recorded in {path}; "
                "rerun the same command to continue",
                file=sys.stderr,
            )
            raise
        finally:
            bar.close()
            writer.close()
        summary = summarise(load_results(path), conditions, seeds)
    summary["sweep"] = {
        k: v
        for k, v in _manifest(trial, conditions, seeds, n_jobs, backend).items()
        if k != "conditions"
    }
    markdown = summary_markdown(summary)
    _write_text(out / "summary.md", markdown)
    _write_json(out / "summary.json", summary)
    if plot:
        plot_success(summary, out / "success_rate.png")
    if echo:
        print(markdown)
    return summary


def _check_conditions(conditions) -> dict[str, dict]:
    if not isinstance(conditions, Mapping) or not conditions:
        raise ExperimentError("conditions must be a non-empty dict: name -> parameters")
    out = {}
    for name, params in conditions.items():
        if not isinstance(name, str) or not name:
            raise ExperimentError(f"condition names must be non-empty strings, got {name!r}")
        if not isinstance(params, Mapping):
            raise ExperimentError(f"condition {name!r}: parameters must be a dict, got {params!r}")
        params = _jsonable(dict(params))
        try:
            json.dumps(params, allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise ExperimentError(
                f"condition {name!r}: parameters must be JSON-able ({exc})"
            ) from exc
        out[name] = params
    return out


def _check_seeds(seeds) -> list[int]:
    if isinstance(seeds, (str, bytes)) or not isinstance(seeds, Iterable):
        raise ExperimentError(f"seeds must be a sequence of integers >= 0, got {seeds!r}")
    seeds = list(seeds)
    bad = [s for s in seeds if isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 0]
    if bad or not seeds:
        raise ExperimentError(f"seeds must be a non-empty sequence of integers >= 0, got {seeds!r}")
    if len(set(seeds)) != len(seeds):
        raise ExperimentError(f"seeds repeat: {seeds}")
    return [int(s) for s in seeds]


def _check_jobs(n_jobs) -> int:
    if isinstance(n_jobs, bool) or not isinstance(n_jobs, (int, np.integer)):
        raise ExperimentError(f"n_jobs must be an integer >= 1 or -1, got {n_jobs!r}")
    if not (n_jobs >= 1 or n_jobs == -1):
        raise ExperimentError(f"n_jobs must be an integer >= 1 or -1, got {n_jobs!r}")
    return int(n_jobs)


def _canonical(params) -> str:
    return json.dumps(params, sort_keys=True)


def _check_params_unchanged(records, conditions, path) -> None:
    for r in records:
        name = r["condition"]
        if name in conditions and _canonical(r.get("params")) != _canonical(conditions[name]):
            raise ExperimentError(
                f"{path} holds condition {name!r} with parameters {r.get('params')}, but the "
                f"grid now gives it {conditions[name]}; use another output folder or rename "
                "the condition (its name is the results key)"
            )


def _pending(records, conditions, seeds, retry_errors) -> list[tuple[str, dict, int]]:
    latest: dict[tuple[str, int], dict] = {}
    for r in records:
        latest[_key(r["condition"], r["seed"])] = r
    todo = []
    for name, params in conditions.items():
        for seed in seeds:
            r = latest.get(_key(name, seed))
            if r is None or (retry_errors and r.get("error") is not None):
                todo.append((name, params, seed))
    return todo


def _run(backend: str, trial, todo, n_jobs) -> Iterator[dict]:
    if not todo:
        return iter(())
    if backend == "serial":
        return (_execute(trial, name, params, seed) for name, params, seed in todo)
    if backend == "ray":
        return _run_ray(trial, todo, n_jobs)
    return _run_joblib(trial, todo, n_jobs)


def _run_joblib(trial, todo, n_jobs) -> Iterator[dict]:
    try:
        from joblib import Parallel, delayed
    except ImportError as exc:  # pragma: no cover - joblib is a dependency of the sweep extra
        raise ExperimentError(
            "backend 'joblib' needs joblib (pip install joblib); or use backend='serial'"
        ) from exc
    parallel = Parallel(n_jobs=n_jobs, return_as="generator_unordered", batch_size=1)
    try:
        yield from parallel(delayed(_execute)(trial, name, p, seed) for name, p, seed in todo)
    except Exception as exc:  # a worker process died (segfault, OOM kill): joblib aborts the batch
        if isinstance(exc, ExperimentError):
            raise
        raise ExperimentError(
            f"the sweep's worker pool failed ({type(exc).__name__}: {exc}); finished trials are "
            "recorded, rerun to continue"
        ) from exc


def _run_ray(trial, todo, n_jobs) -> Iterator[dict]:
    try:
        import ray
    except ImportError as exc:
        raise ExperimentError(
            "backend 'ray' needs the ray package (pip install 'ray'); or use backend='joblib'"
        ) from exc
    if not ray.is_initialized():
        address = os.environ.get("RAY_ADDRESS")
        quiet = {
            # the workers' stdout/stderr stay in Ray's log files unless handctl logs info
            "log_to_driver": _log.isEnabledFor(logging.INFO),
            "logging_level": logging.WARNING,
        }
        if not address:
            quiet["include_dashboard"] = False  # a local Ray: no dashboard server to start
        _log.info("ray.init(address=%r)", address)
        ray.init(address=address, ignore_reinit_error=True, **quiet)
    remote = ray.remote(num_cpus=1)(_execute)
    queue = list(todo)
    limit = len(queue) if n_jobs == -1 else n_jobs
    pending = []
    while queue or pending:
        while queue and len(pending) < limit:
            name, params, seed = queue.pop(0)
            pending.append(remote.remote(trial, name, params, seed))
        done, pending = ray.wait(pending, num_returns=1)
        try:
            yield ray.get(done[0])
        except Exception as exc:  # the task's worker died (a trial's own error is in its record)
            raise ExperimentError(
                f"a Ray task failed ({type(exc).__name__}: {exc}); finished trials are recorded, "
                "rerun to continue"
            ) from exc


def _progress_bar(total: int, done: int, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, initial=done, unit="trial", desc="sweep", disable=not enabled)


def _manifest(trial, conditions, seeds, n_jobs, backend) -> dict:
    from handctl.run.provenance import numerical_stack

    if isinstance(trial, str):
        name = trial
    else:
        name = f"{getattr(trial, '__module__', '?')}:{getattr(trial, '__qualname__', repr(trial))}"
    return {
        "trial": name,
        "conditions": conditions,
        "seeds": list(seeds),
        "n_jobs": n_jobs,
        "backend": backend,
        "provenance": numerical_stack(),
        "results": RESULTS_FILE,
        "written_at": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
    }


# --------------------------------------------------------------------------------------------
# summary


def wilson_interval(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """The Wilson score interval (95 % by default) of a success rate of ``successes`` / ``n``."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def summarise(records: Sequence[dict], conditions: Mapping[str, Mapping], seeds: Sequence[int]):
    """Per condition of the grid: trials, successes, rate, 95 % interval, errors, missing.

    Uses the newest record of each (condition, seed) of the grid; others in the file are
    ignored. A trial that raised counts as a trial and a failure.
    """
    latest: dict[tuple[str, int], dict] = {}
    for r in records:
        latest[_key(r["condition"], r["seed"])] = r
    rows = []
    for name, params in conditions.items():
        done = [latest[_key(name, s)] for s in seeds if _key(name, s) in latest]
        ok = [
            r
            for r in done
            if r.get("error") is None and (r.get("result") or {}).get("success") is True
        ]
        errors = [r for r in done if r.get("error") is not None]
        walls = [float(r.get("wall_time_s", 0.0)) for r in done]
        lo, hi = wilson_interval(len(ok), len(done))
        rows.append(
            {
                "condition": name,
                "params": params,
                "trials": len(done),
                "successes": len(ok),
                "success_rate": len(ok) / len(done) if done else None,
                "ci95": [lo, hi],
                "errors": len(errors),
                "missing": len(seeds) - len(done),
                "median_wall_time_s": float(np.median(walls)) if walls else None,
                "failed_seeds": sorted(int(r["seed"]) for r in done if r not in ok),
            }
        )
    n = sum(r["trials"] for r in rows)
    k = sum(r["successes"] for r in rows)
    return {
        "conditions": rows,
        "total": {
            "trials": n,
            "successes": k,
            "errors": sum(r["errors"] for r in rows),
            "missing": sum(r["missing"] for r in rows),
            "success_rate": k / n if n else None,
        },
    }


def summary_markdown(summary: dict) -> str:
    """The summary as a Markdown table (one row per condition)."""
    lines = [
        "| condition | trials | successes | success rate | 95 % interval | errors | missing "
        "| median wall [s] |",
        "|---|---:|---:|---:|---|---:|---:|---:|",
    ]
    for r in summary["conditions"]:
        rate = "-" if r["success_rate"] is None else f"{100 * r['success_rate']:.0f} %"
        lo, hi = r["ci95"]
        wall = "-" if r["median_wall_time_s"] is None else f"{r['median_wall_time_s']:.1f}"
        lines.append(
            f"| {r['condition']} | {r['trials']} | {r['successes']} | {rate} "
            f"| {100 * lo:.0f}-{100 * hi:.0f} % | {r['errors']} | {r['missing']} | {wall} |"
        )
    t = summary["total"]
    rate = "-" if t["success_rate"] is None else f"{100 * t['success_rate']:.0f} %"
    lines.append(
        f"\n{t['trials']} trials, {t['successes']} successes ({rate}), {t['errors']} errors, "
        f"{t['missing']} missing. Success: the trial's result['success'] is True; the interval "
        "is Wilson's."
    )
    return "\n".join(lines) + "\n"


def plot_success(summary: dict, path: str | Path) -> Path:
    """A bar plot (PNG) of the success rate per condition with its 95 % interval."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    rows = summary["conditions"]
    names = [r["condition"] for r in rows]
    rates = [r["success_rate"] or 0.0 for r in rows]
    lo = [max(0.0, rate - r["ci95"][0]) for rate, r in zip(rates, rows, strict=True)]
    hi = [max(0.0, r["ci95"][1] - rate) for rate, r in zip(rates, rows, strict=True)]
    fig = Figure(figsize=(max(4.0, 0.55 * len(rows) + 1.5), 3.6), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    x = np.arange(len(rows))
    ax.bar(x, [100 * v for v in rates], color="tab:blue", alpha=0.8)
    ax.errorbar(
        x,
        [100 * v for v in rates],
        yerr=[[100 * v for v in lo], [100 * v for v in hi]],
        fmt="none",
        ecolor="black",
        capsize=3,
        lw=1,
    )
    for xi, r in zip(x, rows, strict=True):
        ax.text(
            xi,
            2,
            f"n={r['trials']}",
            ha="center",
            va="bottom",
            fontsize=7,
            rotation=90,
            color="white",
        )
    ax.axhline(95, color="tab:red", lw=0.8, ls="--")
    ax.set_xticks(x, names, rotation=45, ha="right", fontsize=8)
    ax.set_ylim(0, 105)
    ax.set_ylabel("success rate [%]")
    ax.set_title("success rate per condition (95 % Wilson interval)", fontsize=9)
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp.png")
    with writing(path):
        fig.savefig(tmp, dpi=120)
        tmp.replace(path)
    return path


# --------------------------------------------------------------------------------------------
# helpers


def _jsonable(x):
    if isinstance(x, Mapping):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, Path):
        return str(x)
    return x


def _write_text(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with writing(path):
        tmp.write_text(text)
        tmp.replace(path)


def _write_json(path: Path, data: dict) -> None:
    _write_text(path, json.dumps(_jsonable(data), indent=2, sort_keys=False) + "\n")
