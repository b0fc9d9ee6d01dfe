"""A run folder in Rerun (``handctl replay RUN_DIR``): watch a run in 3D and in time.

Reads what every experiment and the demo write (``log.npz``, one row per control cycle, and
``summary.json``) and turns it into a Rerun recording on the timeline ``time`` [s] since the run
started, one frame per control cycle:

``world/hand/<finger>``, ``world/hand/palm``
    the hand's links, posed from the logged joints by Pinocchio's forward kinematics of the run's
    hand model (the shipped hand, mount and coupling the summary names): a line strip per finger
    through its joint origins to the pad's centre, the pad a sphere of the fingertip's radius.
``world/object/true``, ``world/object/tracked``, ``world/object/target``
    the object's pose by the simulator's truth (solid), as the controller tracks it (wireframe),
    and the target pose of the schedule (axes).
``world/contacts/<finger>/{point,normal,measured,planned,true}``
    each estimated contact (larger while the finger is the active one), its normal (object to
    finger, 1 cm long) and its forces as arrows that end at the contact, pushing the object, at
    :data:`FORCE_SCALE`: the measured and the planned normal force (along the estimated
    normal), and the true contact force (the simulator's vector).
``cloud/points``
    the contact cloud: every valid contact in the tracked object frame, each at the cycle it was
    seen (the cloud's view shows all points up to the time cursor, so it grows).
``status/phase``, ``status/active_finger``
    the schedule's phase (the gait's state) and the exploring finger, at every change.
``plots/...``
    time plots: ``force/<finger>/{measured,planned,true}`` [N]; ``pose_error/...`` (truth
    against target) and ``tracking_error/...`` (truth against the tracked pose) [mm, deg];
    ``stability`` (of the passive grasp, eq. 2), ``manipulability/<finger>`` and
    ``joint_margin/<finger>`` [-] every :data:`QUALITY_EVERY` cycles; from a demo's summary,
    ``phi/<finger>`` (the exploration objective at each exploration's start and end) and
    ``joint_margin/<finger>/regrasp`` (the margins after each regrasp).

Rerun is the optional extra ``handctl[viz]`` (``pip install 'handctl[viz]'``); without it
:func:`require_rerun` is a :class:`~handctl.errors.HandctlError` naming the extra. A saved
recording opens with ``rerun FILE.rrd`` (the viewer ships with rerun-sdk).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any

import numpy as np

from handctl.errors import ExperimentError, HandctlError
from handctl.run.outputs import writing

if TYPE_CHECKING:
    from rerun import RecordingStream

    from handctl.model.hand import HandModel

#: the optional extra that brings Rerun
EXTRA = "viz"
#: how to install it
INSTALL = "pip install 'handctl[viz]'"
#: force arrows: length per newton [m/N] (1 N is 2 cm: a pad is ~1 cm across)
FORCE_SCALE = 0.02
#: length of a contact normal's arrow [m]
NORMAL_LENGTH = 0.01
#: the slower quality plots (stability, manipulability, joint margins) every this many cycles
QUALITY_EVERY = 5
#: the file ``--rerun`` writes into a run folder
RECORDING = "recording.rrd"
#: the columns of ``log.npz`` a replay needs (:class:`handctl.run.episode.Episode` writes them)
REQUIRED: tuple[str, ...] = ("t", "phase", "q", "roles", "valid", "p_world_contact")
REQUIRED += ("f_measured", "f_desired", "T_estimate", "T_target", "T_true", "true_contact_force")

#: the role of the exploring finger in the log's ``roles`` (0 free, 1 passive: it holds):
#: ``handctl.controller.control.Role.ACTIVE``, not imported (the controller is not needed to read a
# log)
ACTIVE = 2
#: per-finger colours (RGB), in the hand's finger order
FINGER_COLORS = ((214, 39, 40), (31, 119, 180), (44, 160, 44), (255, 127, 14), (148, 103, 189))

Color = tuple[int, ...]  # RGB or RGBA, 0..255
Colors = Sequence[Color]


def require_rerun() -> ModuleType:
    """The ``rerun`` module, or a HandctlError naming the extra that installs it."""
    try:
        import rerun
    except ImportError:
        raise HandctlError(
            f"replaying a run needs the optional extra handctl[{EXTRA}] (rerun-sdk): {INSTALL}"
        ) from None
    return rerun


def rerun_available() -> bool:
    """Whether the extra ``handctl[viz]`` is installed (without importing Rerun)."""
    import importlib.util

    return importlib.util.find_spec("rerun") is not None


class RunLog:
    """The per-cycle log of a run folder, column-wise (``log["q"]`` is (k, nq)); ``len`` is
    the number of cycles, as for :class:`handctl.run.episode.CycleLog`."""

    def __init__(self, columns: Mapping[str, np.ndarray]):
        self._columns = dict(columns)

    def __len__(self) -> int:
        return len(self._columns["t"])

    def __getitem__(self, key: str) -> np.ndarray:
        return self._columns[key]

    def __contains__(self, key: object) -> bool:
        return key in self._columns


@dataclass(frozen=True)
class Run:
    """A run folder read back: its folder, its per-cycle log and its summary."""

    folder: Path
    log: RunLog
    summary: dict[str, Any]


def check_run(folder: str | os.PathLike[str]) -> Path:
    """``folder`` as a Path if it is a run folder (it holds ``log.npz`` and ``summary.json``),
    else an ExperimentError saying what is missing."""
    path = Path(folder)
    if not path.is_dir():
        raise ExperimentError(f"{str(folder)!r} is not a folder (a run folder holds log.npz)")
    missing = [n for n in ("log.npz", "summary.json") if not (path / n).is_file()]
    if missing:
        raise ExperimentError(
            f"{str(folder)!r} is not a run folder: no {' and no '.join(missing)} in it "
            "(written by 'handctl demo' and 'handctl experiment NAME')"
        )
    return path


def load_run(folder: str | os.PathLike[str]) -> Run:
    """Read the run folder ``folder``; an ExperimentError if it is not one or its log lacks a
    column a replay needs (:data:`REQUIRED`)."""
    path = check_run(folder)
    try:
        with np.load(path / "log.npz", allow_pickle=False) as npz:
            columns = {name: npz[name] for name in npz.files}
        summary = json.loads((path / "summary.json").read_text())
    except (OSError, ValueError) as exc:
        raise ExperimentError(f"cannot read the run folder {str(folder)!r}: {exc}") from exc
    missing = [c for c in REQUIRED if c not in columns]
    if missing:
        raise ExperimentError(
            f"{str(folder)!r}: log.npz has no column {', '.join(missing)}; "
            f"it has {', '.join(sorted(columns))}"
        )
    if not isinstance(summary, dict):
        raise ExperimentError(f"{str(folder)!r}: summary.json is not a JSON object")
    return Run(path, RunLog(columns), summary)


def run_hand(summary: Mapping[str, Any]) -> HandModel:
    """The HandModel a run used: the summary's shipped hand (``hand``, default Shadow), on its
    mount (``mount``; Fig. 5 runs are palm down) and coupled if ``coupled``."""
    from handctl.benchmarks.harness import HANDS, hand_mount
    from handctl.sim.scene import mounted_hand

    name = summary.get("hand", "shadow")
    if name not in HANDS:
        raise ExperimentError(f"the run's hand {name!r} is not a shipped hand: {', '.join(HANDS)}")
    kwargs = {"coupled": True} if summary.get("coupled") else {}
    T_world_base = hand_mount(summary.get("mount", "palm-down"), name)
    hand: HandModel = mounted_hand(name, T_world_base=T_world_base, **kwargs)
    return hand


# -- what is drawn, computed from the log ------------------------------------------------------


def finger_chains(hand: HandModel) -> list[tuple[int, ...]]:
    """Per finger, the Pinocchio joint ids that move its tip, root first."""
    model = hand.model
    chains = []
    for fid in hand.tip_frame_ids:
        joint, chain = model.frames[int(fid)].parentJoint, []
        while joint > 0:
            chain.append(joint)
            joint = model.parents[joint]
        chains.append(tuple(reversed(chain)))
    return chains


def link_points(hand: HandModel, q: np.ndarray) -> np.ndarray:
    """``p_world`` (k, nf, n, 3) [m] of each finger's joint origins, root first, and its pad
    centre last, at every logged q (k, nq) (fingers with fewer joints repeat their root)."""
    import pinocchio as pin

    model, data = hand.model, hand.model.createData()
    chains = finger_chains(hand)
    n = max(len(c) for c in chains) + 1
    out = np.empty((len(q), len(chains), n, 3))
    for k, qk in enumerate(q):
        pin.forwardKinematics(model, data, qk)
        for i, (chain, fid) in enumerate(zip(chains, hand.tip_frame_ids, strict=True)):
            pts = [data.oMi[j].translation for j in chain]
            pts.append(pin.updateFramePlacement(model, data, int(fid)).translation)
            pts = [pts[0]] * (n - len(pts)) + pts
            out[k, i] = pts
    return out


def contact_normals(log: RunLog) -> np.ndarray:
    """Unit contact normals (k, nf, 3), object to finger: the estimator's (``n_world_contact``)
    where the log has them, else (older logs) from the tracked object's centre to the contact,
    the normal of a sphere."""
    if "n_world_contact" in log:
        return np.asarray(log["n_world_contact"], dtype=float)
    d = log["p_world_contact"] - log["T_estimate"][:, None, :3, 3]
    with np.errstate(invalid="ignore", divide="ignore"):
        n: np.ndarray = d / np.linalg.norm(d, axis=2, keepdims=True)
    return n


def tracked(log: RunLog) -> np.ndarray:
    """(k,) bool: the cycles the controller had an object pose (the log holds the identity
    before it had one)."""
    identity: np.ndarray = np.all(log["T_estimate"] == np.eye(4), axis=(1, 2))
    return ~identity


def contact_cloud(log: RunLog) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The contact cloud: every valid contact of a finger that holds or explores, in the
    tracked object frame: (cycle indices (N,), finger indices (N,), ``p_object`` (N, 3) [m])."""
    T, p = log["T_estimate"], log["p_world_contact"]
    k, i = np.nonzero(log["valid"] & (log["roles"] != 0) & tracked(log)[:, None])
    R, c = T[k, :3, :3], T[k, :3, 3]
    return k, i, np.einsum("nji,nj->ni", R, p[k, i] - c)


def quality(log: RunLog, hand: HandModel) -> dict[str, np.ndarray]:
    """Every :data:`QUALITY_EVERY` cycles (NaN between): ``stability`` (k,) of the passive
    grasp, ``manipulability`` (k, nf) at the contacts and ``joint_margin`` (k, nf) [-]."""
    from handctl.benchmarks.exp_demo import quality_per_cycle
    from handctl.planning.prediction import joint_margin

    m, s = quality_per_cycle(log, hand)  # it takes every 5th cycle, as QUALITY_EVERY says
    margins = np.full((len(log), len(hand.finger_names)), np.nan)
    for k in range(0, len(log), QUALITY_EVERY):
        margins[k] = [joint_margin(hand, f, log["q"][k]) for f in hand.finger_names]
    return {"stability": s, "manipulability": m, "joint_margin": margins}


def changes(values: np.ndarray) -> np.ndarray:
    """Indices where a sequence (k,) takes a new value (the first one included)."""
    values = np.asarray(values)
    if not len(values):
        return np.zeros(0, dtype=int)
    return np.concatenate([[0], np.flatnonzero(values[1:] != values[:-1]) + 1])


def active_fingers(log: RunLog, fingers: tuple[str, ...]) -> np.ndarray:
    """(k,) the name of the active (exploring) finger at every cycle, ``"none"`` if none."""
    roles = log["roles"]
    names = np.array([*fingers, "none"])
    first = np.where((roles == ACTIVE).any(axis=1), np.argmax(roles == ACTIVE, axis=1), -1)
    return names[first]


# -- the recording ------------------------------------------------------------------------------


def record(run: Run, rec: RecordingStream) -> None:
    """Log ``run`` into the Rerun RecordingStream ``rec`` (entities: the module's docstring)."""
    rr = require_rerun()
    log, hand = run.log, run_hand(run.summary)
    t = np.asarray(log["t"], dtype=float)
    time = _time(rr, t)
    fingers = hand.finger_names
    colors = [FINGER_COLORS[i % len(FINGER_COLORS)] for i in range(len(fingers))]

    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    _log_hand(rr, rec, time, hand, log, colors)
    _log_object(rr, rec, time, log, run.summary)
    _log_contacts(rr, rec, t, hand, log, colors)
    _log_cloud(rr, rec, t, log, run.summary, colors)
    _log_status(rr, rec, t, log, fingers)
    _log_plots(rr, rec, t, hand, log, run.summary, colors)


def _time(rr: ModuleType, t: np.ndarray) -> Any:
    """The timeline ``time`` at the times ``t`` (k,) [s], in whole nanoseconds (Rerun's unit;
    rounded, so 0.095 s is 95 ms, not 94.999999 ms)."""
    ns = np.round(np.asarray(t, dtype=float) * 1e9).astype(np.int64)
    return rr.TimeColumn("time", duration=ns.astype("timedelta64[ns]"))


def _partitioned(
    rr: ModuleType,
    rec: RecordingStream,
    entity: str,
    t: np.ndarray,
    rows: list[Any],
    archetype: Any,
    **fields: Any,
) -> None:
    """``send_columns`` of a per-cycle batch of 0..n instances (``rows``: one list of instance
    indices per cycle; ``fields``: name -> (N, ...) values of all the instances, in order)."""
    lengths = np.array([len(r) for r in rows])
    cols = archetype.columns(**fields).partition(lengths)
    rec.send_columns(entity, indexes=[_time(rr, t)], columns=cols)


def _log_hand(
    rr: ModuleType, rec: RecordingStream, time: Any, hand: HandModel, log: RunLog, colors: Colors
) -> None:
    pts = link_points(hand, log["q"])  # (k, nf, n, 3)
    k, nf, n, _ = pts.shape
    for i, finger in enumerate(hand.finger_names):
        entity = f"world/hand/{finger}"
        rec.log(entity, rr.LineStrips3D.from_fields(radii=0.003, colors=colors[i]), static=True)
        rec.send_columns(
            entity,
            indexes=[time],
            columns=rr.LineStrips3D.columns(strips=pts[:, i]).partition(np.ones(k, dtype=int)),
        )
        tip = f"{entity}/pad"
        rec.log(
            tip,
            # see-through: the contact and its arrows are inside the pad's sphere
            rr.Points3D.from_fields(radii=float(hand.tip_radii[i]), colors=(*colors[i], 70)),
            static=True,
        )
        rec.send_columns(tip, indexes=[time], columns=rr.Points3D.columns(positions=pts[:, i, -1]))
    palm = pts[:, :, 0]  # the fingers' roots, closed into an outline
    palm = np.concatenate([palm, palm[:, :1]], axis=1)
    rec.log("world/hand/palm", rr.LineStrips3D.from_fields(radii=0.003), static=True)
    rec.send_columns(
        "world/hand/palm",
        indexes=[time],
        columns=rr.LineStrips3D.columns(strips=palm).partition(np.ones(k, dtype=int)),
    )


def _shape(rr: ModuleType, summary: Mapping[str, Any], solid: bool) -> Any:
    """The object's shape in its own frame (symmetry axis z) from the summary's ``object``."""
    obj = summary.get("object", {})
    r = float(obj.get("diameter_m", 0.05)) / 2
    half = float(obj.get("length_m") or 2 * r) / 2
    shape = obj.get("shape", "sphere")
    mode = rr.components.FillMode.Solid if solid else rr.components.FillMode.MajorWireframe
    color = (200, 200, 200, 110) if solid else (255, 200, 0)
    if shape == "cylinder":
        return rr.Cylinders3D(lengths=2 * half, radii=r, colors=color, fill_mode=mode)
    if shape == "superquadric":  # a rounded cube: its box
        return rr.Boxes3D(half_sizes=[r, r, r], colors=color, fill_mode=mode)
    c = half if shape == "ellipsoid" else r
    return rr.Ellipsoids3D(half_sizes=[r, r, c], colors=color, fill_mode=mode)


def _transforms(rr: ModuleType, T: np.ndarray) -> Any:
    """Transform3D columns of poses (k, 4, 4)."""
    from scipy.spatial.transform import Rotation

    quat = Rotation.from_matrix(T[:, :3, :3]).as_quat()  # x, y, z, w: Rerun's order
    return rr.Transform3D.columns(translation=T[:, :3, 3], quaternion=quat)


def _log_object(
    rr: ModuleType, rec: RecordingStream, time: Any, log: RunLog, summary: Mapping[str, Any]
) -> None:
    rec.log("world/object/true/shape", _shape(rr, summary, solid=True), static=True)
    rec.send_columns("world/object/true", indexes=[time], columns=_transforms(rr, log["T_true"]))
    rec.log("world/object/tracked/shape", _shape(rr, summary, solid=False), static=True)
    seen = tracked(log)
    if seen.any():
        t = np.asarray(log["t"], dtype=float)[seen]
        rec.send_columns(
            "world/object/tracked",
            indexes=[_time(rr, t)],
            columns=_transforms(rr, log["T_estimate"][seen]),
        )
    rec.log("world/object/target", rr.TransformAxes3D(axis_length=0.03), static=True)
    rec.send_columns(
        "world/object/target", indexes=[time], columns=_transforms(rr, log["T_target"])
    )


def _log_contacts(
    rr: ModuleType,
    rec: RecordingStream,
    t: np.ndarray,
    hand: HandModel,
    log: RunLog,
    colors: Colors,
) -> None:
    n = contact_normals(log)
    p = log["p_world_contact"]
    valid = log["valid"] & np.all(np.isfinite(p), axis=2) & np.all(np.isfinite(n), axis=2)
    roles = log["roles"]
    into = -n
    # (vectors, colour, radius [m], pushing): a force arrow ends at the contact, from outside the
    # object (it pushes the object there); the normal starts at the contact, outwards
    arrows = {
        "normal": (n * NORMAL_LENGTH, (160, 160, 160), 0.0004, False),
        "measured": (into * FORCE_SCALE * log["f_measured"][..., None], (0, 90, 255), 0.0012, True),
        "planned": (into * FORCE_SCALE * log["f_desired"][..., None], (255, 60, 0), 0.0008, True),
        "true": (log["true_contact_force"] * FORCE_SCALE, (0, 180, 0), 0.0008, True),
    }
    for i, finger in enumerate(hand.finger_names):
        rows = [[0] if v else [] for v in valid[:, i]]
        ok = valid[:, i]
        base = f"world/contacts/{finger}"
        radii = np.where(roles[ok, i] == ACTIVE, 0.004, 0.0025)
        _partitioned(
            rr,
            rec,
            f"{base}/point",
            t,
            rows,
            rr.Points3D,
            positions=p[ok, i],
            radii=radii,
            colors=np.tile(colors[i], (int(ok.sum()), 1)),
        )
        for name, (vectors, color, radius, pushing) in arrows.items():
            v = vectors[ok, i]
            style = rr.Arrows3D.from_fields(colors=color, radii=radius)
            rec.log(f"{base}/{name}", style, static=True)
            origins = p[ok, i] - v if pushing else p[ok, i]
            _partitioned(
                rr, rec, f"{base}/{name}", t, rows, rr.Arrows3D, origins=origins, vectors=v
            )


def _log_cloud(
    rr: ModuleType,
    rec: RecordingStream,
    t: np.ndarray,
    log: RunLog,
    summary: Mapping[str, Any],
    colors: Colors,
) -> None:
    k, i, p_object = contact_cloud(log)
    rec.log("cloud", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log("cloud/shape", _shape(rr, summary, solid=False), static=True)
    if not len(k):
        return
    cycles, counts = np.unique(k, return_counts=True)  # k is sorted (np.nonzero, row-major)
    rows = [range(c) for c in counts]
    palette = np.array(colors)[i]
    _partitioned(
        rr,
        rec,
        "cloud/points",
        t[cycles],
        rows,
        rr.Points3D,
        positions=p_object,
        colors=palette,
        radii=np.full(len(k), 0.0008),
    )


def _log_status(
    rr: ModuleType, rec: RecordingStream, t: np.ndarray, log: RunLog, fingers: tuple[str, ...]
) -> None:
    for entity, values in (
        ("status/phase", np.asarray(log["phase"]).astype(str)),
        ("status/active_finger", active_fingers(log, fingers)),
    ):
        at = changes(values)
        rec.send_columns(
            entity,
            indexes=[_time(rr, t[at])],
            columns=rr.TextLog.columns(text=values[at], level=["INFO"] * len(at)),
        )


def _series(
    rr: ModuleType,
    rec: RecordingStream,
    entity: str,
    t: np.ndarray,
    y: np.ndarray,
    color: Color,
    points: bool = False,
) -> None:
    """A time plot of y (k,) (NaN values are left out)."""
    ok = np.isfinite(y)
    if not ok.any():
        return
    parts = entity.split("/")[2:] or entity.split("/")[-1:]  # below plots/GROUP: "ff measured"
    name = " ".join(parts)
    style = rr.SeriesPoints if points else rr.SeriesLines
    rec.log(entity, style(colors=color, names=name), static=True)
    rec.send_columns(
        entity,
        indexes=[_time(rr, t[ok])],
        columns=rr.Scalars.columns(scalars=y[ok]),
    )


def _log_plots(
    rr: ModuleType,
    rec: RecordingStream,
    t: np.ndarray,
    hand: HandModel,
    log: RunLog,
    summary: Mapping[str, Any],
    colors: Colors,
) -> None:
    from handctl.run.scenarios import pose_errors

    n = contact_normals(log)
    true_normal = -np.einsum("kij,kij->ki", log["true_contact_force"], np.nan_to_num(n))
    for i, finger in enumerate(hand.finger_names):
        if not (log["valid"][:, i].any() or log["f_desired"][:, i].any()):
            continue  # a finger that takes no part (the little finger)
        light = tuple(int(c + (255 - c) * 0.5) for c in colors[i])
        base = f"plots/force/{finger}"
        _series(rr, rec, f"{base}/measured", t, log["f_measured"][:, i], colors[i])
        _series(rr, rec, f"{base}/planned", t, log["f_desired"][:, i], light)
        true_i = np.where(log["valid"][:, i], true_normal[:, i], np.nan)
        _series(rr, rec, f"{base}/true", t, true_i, (90, 90, 90))

    dp, dr = pose_errors(log["T_true"], log["T_target"])
    _series(rr, rec, "plots/pose_error/position_mm", t, dp * 1e3, (31, 119, 180))
    _series(rr, rec, "plots/pose_error/orientation_deg", t, np.rad2deg(dr), (214, 39, 40))
    seen = tracked(log)
    dp, dr = pose_errors(log["T_true"], log["T_estimate"])
    dp, dr = np.where(seen, dp, np.nan), np.where(seen, dr, np.nan)
    _series(rr, rec, "plots/tracking_error/position_mm", t, dp * 1e3, (31, 119, 180))
    _series(rr, rec, "plots/tracking_error/orientation_deg", t, np.rad2deg(dr), (214, 39, 40))

    q = quality(log, hand)
    _series(rr, rec, "plots/stability", t, q["stability"], (0, 0, 0))
    for i, finger in enumerate(hand.finger_names):
        m = q["manipulability"][:, i] * 1e6
        _series(rr, rec, f"plots/manipulability/{finger}", t, m, colors[i])
        _series(rr, rec, f"plots/joint_margin/{finger}", t, q["joint_margin"][:, i], colors[i])
    _log_gait_summary(rr, rec, t, hand, summary, colors)


def _log_gait_summary(
    rr: ModuleType,
    rec: RecordingStream,
    t: np.ndarray,
    hand: HandModel,
    summary: Mapping[str, Any],
    colors: Colors,
) -> None:
    """What a demo's summary adds: φ at each exploration's ends, the margins at each regrasp."""
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    for i, finger in enumerate(hand.finger_names):
        ends = [
            (e["t"] - e["cycles"] * dt, e["first"], e["t"], e["last"])
            for e in summary.get("explorations", [])
            if e.get("finger") == finger and e.get("first") is not None
        ]
        if ends:
            times = np.array([[a, c] for a, _, c, _ in ends]).ravel()
            phi = np.array([[b, d] for _, b, _, d in ends], dtype=float).ravel()
            _series(rr, rec, f"plots/phi/{finger}", times, phi, colors[i], points=True)
        rows = [r for r in summary.get("joint_margins_per_regrasp", []) if finger in r]
        if rows:
            times = np.array([r["t"] for r in rows], dtype=float)
            margins = np.array([r[finger] for r in rows], dtype=float)
            entity = f"plots/joint_margin/{finger}/regrasp"
            _series(rr, rec, entity, times, margins, colors[i], points=True)


def blueprint(run: Run) -> Any:
    """The viewer's layout: the hand and the object, the contact cloud (everything up to the
    time cursor), the status log and the time plots."""
    rr = require_rerun()
    import rerun.blueprint as rrb

    everything = rrb.VisibleTimeRange(
        "time", start=rr.TimeRangeBoundary.infinite(), end=rr.TimeRangeBoundary.cursor_relative()
    )
    plots = [
        rrb.TimeSeriesView(origin="plots/force", name="forces [N]"),
        rrb.TimeSeriesView(origin="plots/pose_error", name="pose error (truth - target)"),
        rrb.TimeSeriesView(origin="plots/tracking_error", name="tracking error"),
        rrb.TimeSeriesView(origin="plots/stability", name="stability of the passive grasp"),
        rrb.TimeSeriesView(origin="plots/joint_margin", name="joint margins [-]"),
    ]
    if run.summary.get("explorations"):
        plots.append(rrb.TimeSeriesView(origin="plots/phi", name="exploration objective"))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(
                    origin="world", name="hand and object", eye_controls=_eye(rrb, run)
                ),
                rrb.TextLogView(origin="status", name="phase and active finger"),
                row_shares=[4, 1],
            ),
            rrb.Vertical(
                rrb.Spatial3DView(origin="cloud", name="contact cloud", time_ranges=everything),
                rrb.Tabs(*plots),
            ),
        ),
    )


#: where the 3D view's camera starts: this far from the object [m], from the side and above
EYE_OFFSET = (0.22, -0.22, 0.12)


def _eye(rrb: ModuleType, run: Run) -> Any:
    """The 3D view's camera at the start: looking at the object's first (true) position."""
    target = np.asarray(run.log["T_true"][0, :3, 3], dtype=float)
    return rrb.EyeControls3D(position=target + EYE_OFFSET, look_target=target, eye_up=(0, 0, 1))


def save(folder: str | os.PathLike[str], path: str | os.PathLike[str]) -> Path:
    """Write the run folder ``folder`` as a Rerun recording ``path`` (``.rrd``), through a
    temporary file renamed when complete; a write that fails is an OutputError."""
    rr = require_rerun()
    run = load_run(folder)
    path = Path(path)
    tmp = path.with_name(f".{path.name}.partial")
    with writing(path):
        rec = _stream(rr, run)
        rec.save(tmp, default_blueprint=blueprint(run))
        record(run, rec)
        rec.flush()
        rec.disconnect()
        tmp.replace(path)
    return path


def view(folder: str | os.PathLike[str]) -> None:
    """Open the run folder ``folder`` in Rerun's viewer (it needs a display)."""
    rr = require_rerun()
    if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        raise ExperimentError(
            "the Rerun viewer needs a display; use --save FILE.rrd and open it elsewhere "
            "with 'rerun FILE.rrd'"
        )
    run = load_run(folder)
    rec = _stream(rr, run)
    try:
        rec.spawn(default_blueprint=blueprint(run))
    except Exception as exc:  # noqa: BLE001 - re-raised as ours, with Rerun's text
        raise ExperimentError(f"the Rerun viewer did not start: {exc}") from exc
    record(run, rec)
    rec.flush()


def _stream(rr: ModuleType, run: Run) -> RecordingStream:
    rec: RecordingStream = rr.RecordingStream("handctl")
    rec.send_recording_name(run.folder.resolve().name)
    return rec


def save_into(folder: str | os.PathLike[str]) -> Path:
    """``--rerun`` of the demo and the experiments: the run folder's recording, written into it
    as :data:`RECORDING`; returns its path."""
    return save(folder, Path(folder) / RECORDING)
