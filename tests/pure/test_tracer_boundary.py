"""The bpy boundary: engine/tracer/ imports nothing from bpy, gpu, mathutils, the rest of
engine/ or ui/, so tests, worker processes and cluster workers can run it without Blender.

A fresh Python (nothing imported yet) blocks those modules with a meta-path finder that
records every attempt, even one a module catches, then imports every module of the tracer.
The same check run on a small package that breaks the rule on purpose must report it.
"""

import json
import textwrap
from pathlib import Path

from tests.support.processes import REPO_ROOT, run_python

# Blender's modules, and the add-on's own packages outside the tracer.
BLOCKED = ("bpy", "bpy_extras", "bpy_types", "gpu", "gpu_extras", "mathutils", "bmesh",
           "ui", "engine.*")

CHILD = textwrap.dedent("""
    import importlib, importlib.abc, json, pkgutil, sys

    blocked, package = json.loads(sys.argv[1]), sys.argv[2]
    attempts = []

    def outside(name):
        if name == "engine.tracer" or name.startswith("engine.tracer."):
            return False
        return any(name.startswith(b[:-1]) if b.endswith("*") else
                   name == b or name.startswith(b + ".") for b in blocked)

    class Boundary(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if outside(name):
                attempts.append(name)
                raise ImportError(f"{name} is outside the tracer's boundary")

    sys.meta_path.insert(0, Boundary())
    root = importlib.import_module(package)
    imported, failures = [], {}
    for info in pkgutil.iter_modules(root.__path__):
        name = f"{package}.{info.name}"
        try:
            importlib.import_module(name)
            imported.append(name)
        except ImportError as error:
            failures[name] = str(error)
    print(json.dumps({"imported": imported, "failures": failures, "attempts": attempts}))
""")


def imports_across_the_boundary(package, cwd=None):
    """What importing every module of `package` tried to import across the boundary."""
    run = run_python(["-c", CHILD, json.dumps(BLOCKED), package], timeout=120,
                     **({"cwd": cwd} if cwd else {}))
    assert run.returncode == 0, run.stderr[-3000:]
    return json.loads(run.stdout.strip().splitlines()[-1])


def test_every_tracer_module_imports_without_blender_or_the_rest_of_the_engine():
    result = imports_across_the_boundary("engine.tracer")
    assert result["attempts"] == [] and result["failures"] == {}, result
    modules = sorted(p.stem for p in (REPO_ROOT / "engine" / "tracer").glob("*.py")
                     if p.stem != "__init__")
    assert sorted(name.rsplit(".", 1)[1] for name in result["imported"]) == modules


def test_the_check_reports_a_module_that_crosses_the_boundary(tmp_path):
    tracer = tmp_path / "engine" / "tracer"
    tracer.mkdir(parents=True)
    (tmp_path / "engine" / "__init__.py").write_text("")
    (tracer / "__init__.py").write_text("")
    (tracer / "clean.py").write_text("import numpy\n")
    (tracer / "sneaky.py").write_text("try:\n    import mathutils\nexcept ImportError:\n"
                                      "    mathutils = None\n")
    (tracer / "leaky.py").write_text("from ..export import scene\n")
    result = imports_across_the_boundary("engine.tracer", cwd=Path(tmp_path))
    assert sorted(result["attempts"]) == ["engine.export", "mathutils"]
    assert sorted(result["failures"]) == ["engine.tracer.leaky"]
