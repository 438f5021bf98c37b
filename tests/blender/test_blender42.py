"""What differs on Blender 4.2 LTS (docs/compatibility.md) that no other test shows: the
bpy module's crash at exit that tests/support/processes.py works around, held to what it
is, so that the workaround goes when a bpy no longer needs it (and is never applied where
it is not needed)."""

import textwrap

from tests.support.processes import bpy_crashes_at_exit, run_python

# Nothing of Lumina: a PropertyGroup whose property has an update callback.
UPDATE_CALLBACK = textwrap.dedent("""
    import bpy

    def changed(self, context):
        pass

    class Probe(bpy.types.PropertyGroup):
        flag: bpy.props.BoolProperty(name="Flag", update=changed)

    bpy.utils.register_class(Probe)
    print("REGISTERED", bpy.app.version_string)
""")


def test_the_exit_crash_is_bpy_s_and_the_workaround_only_where_it_crashes():
    import subprocess
    import sys

    plain = subprocess.run([sys.executable, "-c", UPDATE_CALLBACK], capture_output=True,
                           text=True, timeout=120)
    assert "REGISTERED" in plain.stdout, plain.stderr[-2000:]
    crashes = bpy_crashes_at_exit()
    print(f"\nBLENDER {plain.stdout.split()[-1]} | a registered update callback: exit code "
          f"{plain.returncode}")
    # bpy 4.x: SIGSEGV in its teardown; bpy 5.0: a clean exit (no workaround applied).
    assert plain.returncode == (-11 if crashes else 0), plain.stderr[-2000:]
    ended = run_python(["-c", UPDATE_CALLBACK], timeout=120)
    assert ended.returncode == 0 and "REGISTERED" in ended.stdout, ended.stderr[-2000:]
