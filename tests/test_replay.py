"""``handctl replay``: a run folder in Rerun, read back with Rerun's own reader.

The run folder is made here (a short log of known values in the columns the episode writes), so
no simulation runs: what the recording holds is checked against those values, and the hand's
links against the hand model's own fingertip positions.
"""

from __future__ import annotations

import contextlib
import io
import json
import sys

import numpy as np
import pytest

from handctl import cli
from handctl.run import replay

K = 40  # cycles
DT = 0.005  # control period [s]
FINGERS = ("th", "ff", "mf", "rf", "lf")
ACTIVE_CYCLES = range(20, 30)  # rf explores
UNTRACKED = 3  # the first cycles have no object pose (the log holds the identity)


def pose(p, angle=0.0):
    T = np.eye(4)
    c, s = np.cos(angle), np.sin(angle)
    T[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    T[:3, 3] = p
    return T


@pytest.fixture(scope="module")
def hand():
    return replay.run_hand({"hand": "shadow"})


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory, hand):
    """A run folder of K cycles: the four grasp fingers hold (rf explores in ACTIVE_CYCLES),
    the little finger takes no part; f_measured[k, i] = 0.1 k + i [N]."""
    folder = tmp_path_factory.mktemp("run")
    rng = np.random.default_rng(0)
    k = np.arange(K)
    centre = np.array([0.4, 0.0, -0.05])
    q0 = (hand.lower + hand.upper) / 2
    q = q0 + 0.1 * (hand.upper - hand.lower) * np.sin(0.2 * k)[:, None]
    roles = np.tile([1, 1, 1, 1, 0], (K, 1))
    roles[list(ACTIVE_CYCLES), 3] = 2
    n = rng.normal(size=(K, 5, 3))
    n /= np.linalg.norm(n, axis=2, keepdims=True)
    valid = np.tile([True, True, True, True, False], (K, 1))
    p = centre + 0.025 * n
    p[~valid] = np.nan
    T_true = np.array([pose(centre, 0.01 * j) for j in k])
    T_estimate = np.array([pose(centre + 1e-3, 0.01 * j) for j in k])
    T_estimate[:UNTRACKED] = np.eye(4)
    columns = {
        "t": k * DT,
        "phase": np.where(k < 10, "grasp", np.where(k < 20, "stabilise", "S_R/explore")),
        "q": q,
        "roles": roles,
        "valid": valid,
        "in_contact": valid,
        "p_world_contact": p,
        "n_world_contact": np.where(valid[..., None], n, np.nan),
        "f_measured": 0.1 * k[:, None] + np.arange(5.0),
        "f_desired": np.where(valid, 1.0, 0.0),
        "T_estimate": T_estimate,
        "T_target": np.array([pose(centre) for _ in k]),
        "T_true": T_true,
        "true_contact_force": -n * valid[..., None],
    }
    np.savez_compressed(folder / "log.npz", **columns)
    summary = {
        "hand": "shadow",
        "object": {"shape": "sphere", "diameter_m": 0.05},
        "explorations": [{"t": 0.145, "finger": "rf", "cycles": 10, "first": 1.0, "last": 1.5}],
        "joint_margins_per_regrasp": [{"t": 0.15, "finger": "rf", "th": 0.2, "ff": 0.3}],
    }
    (folder / "summary.json").write_text(json.dumps(summary))
    return folder, columns


def read_back(path) -> dict[str, list[dict]]:
    """The recording at ``path`` by Rerun's reader: entity path -> its temporal chunks as
    columns (each a dict of column name -> list of values)."""
    from rerun.chunk import RrdReader

    out: dict[str, list[dict]] = {}
    for chunk in RrdReader(path).stream().collect().stream():
        if not chunk.is_static:
            batch = chunk.to_record_batch()
            columns = {n: batch.column(n).to_pylist() for n in batch.schema.names if n != "time"}
            time = batch.column("time").cast("int64").to_numpy()  # [ns]
            out.setdefault(chunk.entity_path, []).append({**columns, "time": time * 1e-9})
    return out


def column(chunks: list[dict], name: str) -> list:
    return [v for c in chunks for v in c[name]]


@pytest.fixture(scope="module")
def recording(run_folder, tmp_path_factory):
    pytest.importorskip("rerun")
    path = tmp_path_factory.mktemp("rrd") / "run.rrd"
    assert replay.save(run_folder[0], path) == path
    return read_back(path)


def test_the_recording_holds_the_hand_object_contacts_status_and_plots(recording):
    expected = {
        *(f"/world/hand/{f}" for f in FINGERS),
        *(f"/world/hand/{f}/pad" for f in FINGERS),
        "/world/hand/palm",
        "/world/object/true",
        "/world/object/tracked",
        "/world/object/target",
        *(f"/world/contacts/ff/{a}" for a in ("point", "normal", "measured", "planned", "true")),
        "/cloud/points",
        "/status/phase",
        "/status/active_finger",
        "/plots/force/ff/measured",
        "/plots/force/ff/planned",
        "/plots/pose_error/position_mm",
        "/plots/tracking_error/orientation_deg",
        "/plots/stability",
        "/plots/joint_margin/ff",
        "/plots/phi/rf",
        "/plots/joint_margin/ff/regrasp",
    }
    assert expected <= set(recording)
    # the little finger takes no part: no force plot of it
    assert "/plots/force/lf/measured" not in recording


def test_one_frame_per_cycle_and_the_force_at_a_known_time(recording, run_folder):
    _, columns = run_folder
    for entity in ("/world/hand/ff", "/world/object/true", "/plots/force/ff/measured"):
        assert len(column(recording[entity], "time")) == K, entity
    force = recording["/plots/force/mf/measured"]
    t, f = np.array(column(force, "time")), column(force, "Scalars:scalars")
    k = int(np.argmin(abs(t - 0.1)))  # cycle 20
    assert t[k] == pytest.approx(0.1) and f[k] == [pytest.approx(0.1 * 20 + 2)]
    tracked = np.array(column(recording["/world/object/tracked"], "time"))
    assert len(tracked) == K - UNTRACKED and tracked[0] == pytest.approx(UNTRACKED * DT)


def test_the_pads_are_where_the_hand_model_puts_the_fingertips(recording, run_folder, hand):
    _, columns = run_folder
    pads = column(recording["/world/hand/ff/pad"], "Points3D:positions")
    cfg = hand.configuration()
    for k in (0, 17, K - 1):
        cfg.update(columns["q"][k])
        np.testing.assert_allclose(pads[k][0], cfg.tip_position("ff"), atol=1e-6)


def test_the_contact_cloud_is_every_held_contact_in_the_tracked_object_frame(recording, run_folder):
    _, columns = run_folder
    points = np.concatenate(
        [np.array(p) for p in column(recording["/cloud/points"], "Points3D:positions")]
    )
    T = columns["T_estimate"]
    held = columns["valid"] & (columns["roles"] != 0)
    held[:UNTRACKED] = False
    expected = [
        T[k, :3, :3].T @ (columns["p_world_contact"][k, i] - T[k, :3, 3])
        for k, i in zip(*np.nonzero(held), strict=True)
    ]
    np.testing.assert_allclose(points, expected, atol=1e-6)  # float32 in the recording


def test_the_status_log_has_every_phase_and_the_active_finger_at_each_change(recording):
    phases = column(recording["/status/phase"], "TextLog:text")
    assert [p[0] for p in phases] == ["grasp", "stabilise", "S_R/explore"]
    active = column(recording["/status/active_finger"], "TextLog:text")
    assert [a[0] for a in active] == ["none", "rf", "none"]
    at = np.array(column(recording["/status/active_finger"], "time"))
    np.testing.assert_allclose(at, [0.0, ACTIVE_CYCLES[0] * DT, ACTIVE_CYCLES[-1] * DT + DT])


def run_main(argv):
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        status = cli.main(argv)
    return status, out.getvalue(), err.getvalue()


def test_handctl_replay_save_writes_the_file(run_folder, tmp_path):
    pytest.importorskip("rerun")
    path = tmp_path / "run.rrd"
    status, out, err = run_main(["replay", str(run_folder[0]), "--save", str(path)])
    assert (status, err) == (0, "") and path.is_file() and str(path) in out
    assert [p.name for p in tmp_path.iterdir()] == ["run.rrd"]  # no partial file left


def test_without_the_extra_replay_and_rerun_are_one_error_line_naming_it(
    run_folder, tmp_path, monkeypatch
):
    monkeypatch.setitem(sys.modules, "rerun", None)  # import rerun raises ImportError
    monkeypatch.setattr(replay, "rerun_available", lambda: False)
    for argv in (
        ["replay", str(run_folder[0]), "--save", str(tmp_path / "x.rrd")],
        ["experiment", "fig5", "--rerun", "--out", str(tmp_path / "run")],
        ["demo", "--rerun", "--out", str(tmp_path / "run")],
    ):
        status, out, err = run_main(argv)
        assert status == 2, (argv, err)
        assert err.strip().splitlines()[-1].startswith("handctl: error: "), err
        assert "handctl[viz]" in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


def test_a_folder_that_is_not_a_run_is_refused_where_it_is_parsed(tmp_path):
    status, out, err = run_main(["replay", str(tmp_path), "--save", str(tmp_path / "x.rrd")])
    assert status == 2
    assert err.strip().splitlines()[-1].startswith("handctl: error: replay: argument RUN_DIR")
    assert "log.npz" in err
