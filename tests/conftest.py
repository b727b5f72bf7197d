"""Puts ``tests/`` on the import path so that test support (``support.*``) imports by name."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
