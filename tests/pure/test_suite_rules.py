"""The rules tests/conftest.py sets for the whole suite, checked on small suites of their own:
a skipped test fails the run (unless LUMINA_ALLOW_SKIPS=1), a test outside tests/<layer>/
is refused, and each layer's tests carry its markers, so `-m` selects them."""

import textwrap

from tests.support.processes import REPO_ROOT, run_python

SKIPPING = """
import pytest

def test_runs():
    pass

def test_skips():
    pytest.skip("bpy missing")
"""

MARKED = """
def test_here():
    pass
"""


def run_suite(tmp_path, files, *arguments, env=None):
    """pytest on the files {relative path: source} under tmp_path, with this repository's
    configuration (pyproject.toml) and tests/conftest.py."""
    for relative, source in files.items():
        path = tmp_path / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(textwrap.dedent(source))
    return run_python(["-m", "pytest", "-c", str(REPO_ROOT / "pyproject.toml"),
                       "--rootdir", str(tmp_path), "-p", "tests.conftest", "-p",
                       "no:cacheprovider", "-q", *arguments], env=env, cwd=tmp_path,
                      timeout=120)


def test_a_skip_fails_the_run_unless_skips_are_allowed(tmp_path, monkeypatch):
    monkeypatch.delenv("LUMINA_ALLOW_SKIPS", raising=False)
    files = {"tests/pure/test_skipping.py": SKIPPING}
    strict = run_suite(tmp_path, files, "tests")
    assert strict.returncode == 1, strict.stdout
    assert "1 tests skipped, and no skip is expected" in strict.stdout
    assert "test_skipping.py::test_skips" in strict.stdout
    monkeypatch.setenv("LUMINA_ALLOW_SKIPS", "1")
    allowed = run_suite(tmp_path, files, "tests")
    assert allowed.returncode == 0, allowed.stdout


def test_a_test_outside_a_layer_folder_is_refused(tmp_path):
    run = run_suite(tmp_path, {"tests/misc/test_here.py": MARKED}, "tests")
    assert run.returncode != 0
    assert "tests live in tests/<layer>/" in run.stdout + run.stderr


def test_layers_carry_their_markers(tmp_path):
    files = {f"tests/{layer}/test_{layer}.py": MARKED for layer in ("pure", "cycles")}
    run = run_suite(tmp_path, files, "tests", "-m", "not cycles")
    assert run.returncode == 0 and "1 passed, 1 deselected" in run.stdout, run.stdout
    run = run_suite(tmp_path, files, "tests", "-m", "blender", "--co")
    assert "test_cycles.py::test_here" in run.stdout
    assert "test_pure.py" not in run.stdout
