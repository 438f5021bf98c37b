"""`make gallery` (scripts/gallery.py) runs end to end and reproduces the committed images.

The script renders every feature into a temporary directory (not docs/), so a change in the
engine that breaks a gallery scene, or that changes a picture the docs show, fails here; the
docs are then brought up to date with `make gallery`.
"""

import subprocess
import sys
from pathlib import Path

import numpy as np

from blender_support import read_image

ROOT = Path(__file__).resolve().parent.parent
COMMITTED = ROOT / "docs" / "gallery"
# 8-bit PNGs: a re-render may move a few pixels by a level or two (float32 summation order
# differs between builds); a stale picture moves whole regions.
MEAN_LEVELS = 0.5


def test_gallery_renders_every_committed_image(tmp_path):
    run = subprocess.run([sys.executable, str(ROOT / "scripts" / "gallery.py"),
                          "--output-dir", str(tmp_path)],
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-4000:]
    committed = sorted(p.name for p in COMMITTED.glob("*.png"))
    assert committed and sorted(p.name for p in tmp_path.glob("*.png")) == committed
    for name in committed:
        fresh, docs = read_image(tmp_path / name), read_image(COMMITTED / name)
        assert fresh.shape == docs.shape, name
        mean_levels = float(np.abs(fresh - docs)[..., :3].mean()) * 255
        assert mean_levels < MEAN_LEVELS, (
            f"{name} differs from docs/gallery by {mean_levels:.2f} levels on average: "
            "run `make gallery` and commit the images if the change is intended")
