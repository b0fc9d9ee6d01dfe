"""`../issue22_round2/g2.py` (same arguments) with `conefix` installed first."""

import runpy
from pathlib import Path

import conefix  # noqa: F401  (installs the plan along the normals)

runpy.run_path(str(Path(__file__).parent.parent / "issue22_round2" / "g2.py"), run_name="__main__")
