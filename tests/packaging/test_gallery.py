"""`make gallery` (scripts/gallery.py) runs end to end and reproduces the committed images.

The script renders every feature into a temporary directory (not docs/), so a change in the
engine that breaks a gallery scene, or that changes a picture the docs show, fails here; the
docs are then brought up to date with `make gallery`.
"""

import numpy as np
import pytest

from tests.support.blender import read_image
from tests.support.processes import REPO_ROOT, run_python

COMMITTED = REPO_ROOT / "docs" / "gallery"
# 8-bit PNGs: a re-render may move a few pixels by a level or two (float32 summation order
# differs between builds); a stale picture moves whole regions.
MEAN_LEVELS = 0.5


@pytest.mark.slow
def test_gallery_renders_every_committed_image(tmp_path):
    run = run_python(["-m", "scripts.gallery", "--output-dir", str(tmp_path)], timeout=600)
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
