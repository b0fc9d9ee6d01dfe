"""g2.py with the "normal" mode's magnitudes re-solved along the normals (normfix.py)."""

import runpy
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
import normfix  # noqa: E402, F401 - patches the controller before the demo builds one

runpy.run_path(str(Path(__file__).with_name("g2.py")), run_name="__main__")
