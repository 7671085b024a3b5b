import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from gwtest.plugin import gw_run  # noqa: E402,F401  (the fixture, for every test here)
