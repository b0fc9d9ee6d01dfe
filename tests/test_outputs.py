"""Writes that fail after the work are errors naming what was lost, never a silent success
(handctl/run/outputs.py; the checks before the work are tested on every option in test_cli.py)."""

from __future__ import annotations

import errno

import pytest

from handctl.errors import OutputError
from handctl.run import sweep
from handctl.run.episode import run_folder
from handctl.run.outputs import check_file, check_folder


def test_a_run_folder_whose_write_fails_is_an_error_and_the_last_run_stays(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "summary.json").write_text('{"last": "run"}')
    with pytest.raises(OutputError, match=f"writing '{out}' failed: .*No space left"):
        with run_folder(out) as folder:
            (folder / "summary.json").write_text("{}")
            raise OSError(errno.ENOSPC, "No space left on device")  # the disk fills up
    assert (out / "summary.json").read_text() == '{"last": "run"}'


def test_a_sweep_whose_summary_cannot_be_written_is_an_error(tmp_path):
    (tmp_path / "summary.md").mkdir()  # a folder where the sweep writes its summary file
    conditions = {"a": {"sleep": 0.0}}
    with pytest.raises(OutputError, match="summary.md"):
        sweep.run_sweep(
            "handctl.run.sweep:_selftest_trial",
            conditions,
            [0],
            tmp_path,
            backend="serial",
            progress=False,
            echo=False,
        )
    assert len(sweep.load_results(tmp_path / sweep.RESULTS_FILE)) == 1  # the trial is kept


def test_runs_is_the_one_missing_folder_made_on_the_way(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert check_folder("runs/demo", written_beside=True).name == "demo"
    assert check_file("runs/report.json").name == "report.json"
    for path in ("runs/a/demo", "elsewhere/demo"):
        with pytest.raises(OutputError, match="does not exist"):
            check_folder(path)
    assert list(tmp_path.iterdir()) == []  # checked, nothing made
