"""Test set-up shared by every layer.

Tests live in folders by layer, and each folder's tests carry its markers: pure/ (the
tracer, numpy + embreex, no Blender), blender/ (real Blender through the bpy module),
cycles/ (parity with Cycles) and packaging/ (the extension zips and the docs' gallery).
Every Blender test runs with Lumina registered (the `lumina` fixture). A skipped test fails
the run unless the run allows skips (LUMINA_ALLOW_SKIPS=1): a missing bpy, embreex or GPU
context in the dev venv must not pass as green.
"""

import os

import numpy as np
import pytest

LAYER_MARKERS = {"pure": (), "blender": ("blender",), "cycles": ("blender", "cycles"),
                 "packaging": ("blender",)}


def pytest_collection_modifyitems(config, items):
    for item in items:
        parts = item.nodeid.split("/")
        layer = parts[1] if len(parts) > 2 and parts[0] == "tests" else None
        if layer not in LAYER_MARKERS:
            raise pytest.UsageError(f"{item.nodeid}: tests live in tests/<layer>/ with a "
                                    f"layer of {', '.join(LAYER_MARKERS)}")
        for marker in LAYER_MARKERS[layer]:
            item.add_marker(marker)


SKIPPED = []


def pytest_runtest_logreport(report):
    if report.skipped and not hasattr(report, "wasxfail"):
        SKIPPED.append(report.nodeid)


def pytest_sessionfinish(session, exitstatus):
    if SKIPPED and exitstatus == 0 and os.environ.get("LUMINA_ALLOW_SKIPS") != "1":
        session.exitstatus = 1


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    if SKIPPED and os.environ.get("LUMINA_ALLOW_SKIPS") != "1":
        terminalreporter.write_line(
            f"FAILED: {len(SKIPPED)} tests skipped, and no skip is expected here "
            "(set LUMINA_ALLOW_SKIPS=1 to allow them): " + ", ".join(SKIPPED[:10]), red=True)


@pytest.fixture(autouse=True)
def lumina(request):
    """In a Blender test: the add-on package, registered, and registered again after the
    test whatever the test did to it. None elsewhere (bpy is never imported by pure tests)."""
    if request.node.get_closest_marker("blender") is None:
        yield None
        return
    from tests.support.cycles import ensure_lumina

    addon = ensure_lumina()
    yield addon
    ensure_lumina()


@pytest.fixture
def export_reports(monkeypatch):
    """The ExportReport of every Lumina render in the test (warnings shown to the user)."""
    from tests.support.cycles import intercept_export_reports

    return intercept_export_reports(monkeypatch)


@pytest.fixture
def non_finite_samples(monkeypatch):
    """A list that gets, for every call of the integrator's sanitize (which turns NaN / Inf
    samples black before the film, hiding them from image comparisons), the number of
    non-finite values it was handed."""
    import engine.tracer.integrate

    counts = []
    sanitize = engine.tracer.integrate.sanitize

    def counting_sanitize(rgb, *args, **kwargs):
        counts.append(int(np.count_nonzero(~np.isfinite(rgb))))
        return sanitize(rgb, *args, **kwargs)

    monkeypatch.setattr(engine.tracer.integrate, "sanitize", counting_sanitize)
    return counts
