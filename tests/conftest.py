"""Test set-up: the repository root is importable, so tracer tests can `import engine` without
Blender, and the add-on package can be loaded under the name Blender gives it."""

import sys
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))
