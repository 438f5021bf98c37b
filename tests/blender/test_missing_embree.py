"""Without embreex (a Blender whose Python has no bundled wheel), the add-on still registers
and F12 ends in one error report that says what to install, not a traceback at enable time.

A subprocess: the import of embreex must fail before Lumina's modules are first imported.
"""

import textwrap

from tests.support.processes import run_python

CHILD = textwrap.dedent("""
    import importlib.abc, sys

    class NoEmbree(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path, target=None):
            if name.split(".")[0] == "embreex":
                raise ImportError("embreex hidden by the test")

    sys.meta_path.insert(0, NoEmbree())
    import bpy
    from tests.support.blender import register_addon
    lumina = register_addon()
    print("REGISTERED")
    scene = bpy.context.scene
    scene.render.engine = "LUMINA"
    scene.render.resolution_x = scene.render.resolution_y = 16
    try:
        bpy.ops.render.render()
    except RuntimeError as error:
        print("REPORTED:", error)
    lumina.unregister()
""")


def test_a_missing_embreex_is_reported_with_what_to_install():
    run = run_python(["-c", CHILD], timeout=120)
    assert run.returncode == 0, run.stderr[-3000:]
    assert "REGISTERED" in run.stdout
    reported = [line for line in run.stdout.splitlines() if line.startswith("REPORTED:")]
    assert len(reported) == 1, run.stdout[-3000:]
    assert "embreex" in reported[0] and "install the Lumina extension zip" in reported[0], reported
    assert "Traceback" not in run.stdout + run.stderr
