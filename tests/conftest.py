"""Test set-up: the repository root is importable, so tracer tests can `import engine` without
Blender, and the add-on package can be loaded under the name Blender gives it."""

import sys
from pathlib import Path

import numpy as np

REPO_ROOT = Path(__file__).resolve().parent.parent
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))


import pytest  # noqa: E402


@pytest.fixture
def non_finite_samples(monkeypatch):
    """A list that gets, for every call of the integrator's sanitize (which turns NaN / Inf
    samples black before the film, hiding them from image comparisons), the number of
    non-finite values it was handed."""
    import engine.integrate

    counts = []
    sanitize = engine.integrate.sanitize

    def counting_sanitize(rgb, *args, **kwargs):
        counts.append(int(np.count_nonzero(~np.isfinite(rgb))))
        return sanitize(rgb, *args, **kwargs)

    monkeypatch.setattr(engine.integrate, "sanitize", counting_sanitize)
    return counts
