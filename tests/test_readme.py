"""The README's library example, run verbatim, and the public API it stands on."""

from __future__ import annotations

import contextlib
import io
import re
import subprocess
import sys
from pathlib import Path

import numpy as np

import handctl as hc

README = Path(__file__).resolve().parent.parent / "README.md"


def library_example() -> str:
    text = README.read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.DOTALL)
    found = [b for b in blocks if b.startswith("import handctl as hc\n")]
    assert len(found) == 1, "the README has one library example starting 'import handctl as hc'"
    return found[0]


def test_the_readme_library_example_runs_verbatim_and_prints_what_it_says():
    code = library_example()
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, str(README), "exec"), {"__name__": "__readme__"})
    lines = out.getvalue().splitlines()
    assert len(lines) == 1, f"the example prints one line and nothing else: {lines}"
    forces_text, dropped = lines[0].rsplit("]", 1)
    forces = np.array(forces_text.strip("[ ").split(), dtype=float)
    # what the README says of the line (measured [1.7 0.8 0.8 0.1 0.] on the native kernel and
    # under OPENBLAS_CORETYPE=Prescott, the shipped grasp): held; T, F, M press within the
    # planner's bounds (0.3-3 N planned; a mean over 0.5 s); R at most lightly; L untouched
    assert dropped.strip() == "False"
    thumb, fore, middle, ring, little = forces
    assert all(0.3 <= f <= 3.0 for f in (thumb, fore, middle)), forces
    assert 0.0 <= ring <= 0.8, forces
    assert little == 0.0


def test_the_example_uses_only_the_public_api():
    code = library_example()
    imports = [line for line in code.splitlines() if line.startswith(("import ", "from "))]
    assert imports == ["import handctl as hc"]


def test_every_public_name_resolves_and_is_documented():
    for name in hc.__all__:
        obj = getattr(hc, name)
        if name == "__version__":
            continue
        assert (obj.__doc__ or "").strip(), f"hc.{name} has no docstring"
    assert set(hc.__all__) <= set(dir(hc))


def test_importing_the_controller_api_does_not_import_mujoco():
    code = (
        "import sys, handctl as hc\n"
        "for n in ('LocalManipulationController', 'ControlParams', 'CentroidForcePlanner',\n"
        "          'SurfaceExplorer', 'FingerGait', 'Plant', 'load_hand', 'Episode'):\n"
        "    getattr(hc, n)\n"
        "hc.load_hand('shadow')\n"
        "assert 'mujoco' not in sys.modules, 'mujoco imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
