"""Run-time files come from the installed package, caches go to the user cache folder."""

from __future__ import annotations

import shutil
from importlib import resources
from pathlib import Path

import pytest

from handctl import resources as R
from handctl.errors import HandModelError
from handctl.model.hand import shadow_description, shadow_hand
from handctl.model.synthesis import _cache_path, grasp_search_key


def test_the_shadow_urdf_is_package_data_of_handctl_urdf(monkeypatch):
    monkeypatch.delenv("HANDCTL_URDF_DIR", raising=False)
    shipped = resources.files(R.URDF_PACKAGE) / "shadow_hand.urdf"
    assert shipped.is_file()
    path = shadow_description().urdf_path
    assert Path(path).read_bytes() == shipped.read_bytes()
    assert Path(path).name == "shadow_hand.urdf"


def test_an_unknown_urdf_is_our_error_listing_what_ships(monkeypatch):
    monkeypatch.delenv("HANDCTL_URDF_DIR", raising=False)
    with pytest.raises(HandModelError, match="shadow_hand.urdf"):
        R.urdf_path("no_such_hand.urdf")


def test_handctl_urdf_dir_overrides_the_shipped_folder(tmp_path, monkeypatch):
    monkeypatch.setenv("HANDCTL_URDF_DIR", str(tmp_path))
    assert R.urdf_path("shadow_hand.urdf") == tmp_path / "shadow_hand.urdf"
    assert R.urdf_dir() == tmp_path


def test_the_cache_folder_follows_handctl_cache_then_xdg(tmp_path, monkeypatch):
    monkeypatch.setenv("HANDCTL_CACHE", str(tmp_path / "mine"))
    assert R.cache_dir("grasps") == tmp_path / "mine" / "grasps"
    monkeypatch.delenv("HANDCTL_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert R.cache_dir() == tmp_path / "xdg" / "handctl"


def test_the_grasp_cache_is_in_the_cache_folder_and_keyed_by_content_not_location(
    tmp_path, monkeypatch
):
    monkeypatch.setenv("HANDCTL_CACHE", str(tmp_path / "cache"))
    monkeypatch.delenv("HANDCTL_URDF_DIR", raising=False)

    def path():
        return _cache_path(grasp_search_key(shadow_hand(), 0.025, ("th", "ff", "mf", "rf")))

    here = path()
    assert here.parent == tmp_path / "cache" / "grasps"
    # the same URDF installed somewhere else: the same cache entry
    shutil.copy(shadow_description().urdf_path, tmp_path / "shadow_hand.urdf")
    monkeypatch.setenv("HANDCTL_URDF_DIR", str(tmp_path))
    assert path() == here
    # a different URDF: another entry
    text = (tmp_path / "shadow_hand.urdf").read_text()
    (tmp_path / "shadow_hand.urdf").write_text(text.replace("</robot>", "<!-- x --></robot>"))
    assert path() != here


def test_the_mismatched_hand_urdf_goes_to_the_cache_folder_once(tmp_path, monkeypatch):
    """The campaign's link-length mismatch writes its scaled URDF to the cache, keyed by
    content, not to a new temporary folder per trial."""
    import numpy as np

    from handctl.benchmarks.harness import _mismatched_hand

    monkeypatch.setenv("HANDCTL_CACHE", str(tmp_path))
    monkeypatch.delenv("HANDCTL_URDF_DIR", raising=False)
    hand = shadow_hand()
    longer = _mismatched_hand(hand, 0.05)
    again = _mismatched_hand(hand, 0.05)
    assert Path(longer.description.urdf_path) == Path(again.description.urdf_path)
    assert Path(longer.description.urdf_path).is_relative_to(tmp_path / "mismatched-urdf")
    assert len(list((tmp_path / "mismatched-urdf").iterdir())) == 1
    # the phalanges are 5 % longer: straight fingers reach farther from the hand's root
    q = hand.neutral()
    reach = np.linalg.norm(hand.configuration(q).tip_position("mf"))
    reach_longer = np.linalg.norm(longer.configuration(q).tip_position("mf"))
    assert reach < reach_longer < 1.05 * reach


def test_pyproject_lists_every_subpackage_so_the_wheel_has_it():
    """pyproject.toml lists the packages (the folders are mapped, so setuptools does not look
    for them): a new subpackage of handctl/, sim/ or benchmarks/ must be listed, or the wheel
    lacks it while the editable install still works."""
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11

    root = Path(__file__).resolve().parent.parent
    config = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(config["packages"])
    folders = {
        "handctl": root / "handctl",
        **{k: root / v for k, v in config["package-dir"].items()},
    }
    found = set()
    for name, folder in folders.items():
        for init in folder.rglob("__init__.py"):
            rel = init.parent.relative_to(folder).parts
            found.add(".".join((name, *rel)))
    assert found == listed


def test_numba_caches_the_kernels_in_the_user_cache_folder(tmp_path):
    """Not in ``__pycache__`` next to the source (site-packages for a wheel), and numba's own
    setting is back as it was for other numba users."""
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["HANDCTL_CACHE"] = str(tmp_path)
    code = (
        "import numba\n"
        "before = numba.config.CACHE_DIR\n"
        "import numpy as np\n"
        "from handctl.forces import kernels\n"
        "kernels.max_abs(np.zeros(3))\n"  # compile (and cache) one small kernel of each module
        "from handctl import kernels as cycle\n"
        "cycle._np_min(1.0, 2.0)\n"
        "assert numba.config.CACHE_DIR == before, numba.config.CACHE_DIR\n"
    )
    # the force planners' kernels (handctl.forces.kernels) and the cycle's
    # (handctl.controller.kernels)
    subprocess.run([sys.executable, "-c", code], env=env, check=True)
    for kernel in ("kernels.max_abs-", "kernels._np_min-"):
        cached = list((tmp_path / "numba").rglob(f"{kernel}*.nbi"))
        assert cached, f"no numba index of {kernel} in the cache folder"
