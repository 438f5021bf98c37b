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


# Blender 4.2's config names some scene spaces' transforms with OpenColorIO v1's keys
# (ACEScg: from_reference); OCIO v2 reads them as the scene reference's.
V1_KEYS = """
ocio_profile_version: 2
roles:
  scene_linear: lin
colorspaces:
  - !<ColorSpace>
    name: lin
  - !<ColorSpace>
    name: halved v2
    from_scene_reference: !<MatrixTransform> {matrix: [0.5, 0, 0, 0, 0, 0.5, 0, 0,
                                                       0, 0, 0.5, 0, 0, 0, 0, 1]}
  - !<ColorSpace>
    name: halved v1
    from_reference: !<MatrixTransform> {matrix: [0.5, 0, 0, 0, 0, 0.5, 0, 0,
                                                 0, 0, 0.5, 0, 0, 0, 0, 1]}
  - !<ColorSpace>
    name: doubled v1
    to_reference: !<MatrixTransform> {matrix: [2, 0, 0, 0, 0, 2, 0, 0, 0, 0, 2, 0, 0, 0, 0, 1]}
display_colorspaces:
  - !<ColorSpace>
    name: display
    from_reference: !<MatrixTransform> {matrix: [3, 0, 0, 0, 0, 3, 0, 0, 0, 0, 3, 0, 0, 0, 0, 1]}
"""


def test_ocio_v1_reference_keys_are_the_scene_reference_s(tmp_path):
    import numpy as np

    from engine.export.ocio import Config, reference_key

    (tmp_path / "config.ocio").write_text(V1_KEYS)
    config = Config.read(str(tmp_path / "config.ocio"))
    value = np.array([[0.2, 0.4, 0.8]])
    np.testing.assert_allclose(config.to_scene_linear("halved v1")(value), 2.0 * value)
    np.testing.assert_allclose(config.to_scene_linear("halved v2")(value), 2.0 * value)
    np.testing.assert_allclose(config.to_scene_linear("doubled v1")(value), 2.0 * value)
    # A display space's reference is the display reference: v1 keys do not name it.
    display = config.spaces["display"][0]
    assert reference_key(display, "from", "display") is None
    assert reference_key(display, "from", "scene") == "from_reference"


def test_matrix_bytes_are_the_float32_rows_on_every_blender():
    """mathutils.Matrix has a buffer in Blender 5.0 and none in 4.2 (memoryview raises
    TypeError there): scene.matrix_bytes gives the same row-major float32 bytes either way."""
    import numpy as np
    from mathutils import Matrix

    from engine.export.scene import matrix_bytes

    matrix = Matrix(((1.0, 0.5, 0.0, 2.0), (0.0, 1.0, 0.25, -3.0), (0.1, 0.0, 1.0, 4.0),
                     (0.0, 0.0, 0.0, 1.0)))
    placed = np.frombuffer(matrix_bytes(matrix), np.float32).reshape(4, 4)
    np.testing.assert_array_equal(placed, np.array(matrix, np.float32))
    assert placed[0, 3] == 2.0 and placed[2, 0] == np.float32(0.1)


PROBE_TEST = UPDATE_CALLBACK.replace('print("REGISTERED", bpy.app.version_string)', "") + """

def test_probe():
    assert {outcome}
"""


def test_make_test_blender42_s_pytest_exits_with_pytest_s_status(tmp_path):
    """tests.support.pytest_main (make test-blender42's pytest) gives pytest's exit code
    with an update callback registered: 0 when the tests pass, 1 when one fails, never
    bpy 4.2's -11."""
    for outcome, expected in (("True", 0), ("False", 1)):
        (tmp_path / "test_probe.py").write_text(PROBE_TEST.format(outcome=outcome))
        run = run_python(["-m", "tests.support.pytest_main", str(tmp_path / "test_probe.py"),
                          "-q", "-p", "no:cacheprovider"], timeout=120)
        assert run.returncode == expected, run.stdout[-2000:] + run.stderr[-2000:]


def test_a_module_child_keeps_its_exit_status(tmp_path):
    """run_python(["-m", ...]) on a bpy whose teardown crashes runs the module through
    runpy and exits with the status the module exits with (a plain run elsewhere)."""
    package = tmp_path / "probe_package"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "probe.py").write_text(UPDATE_CALLBACK + "\nimport sys\nsys.exit(3)\n")
    run = run_python(["-m", "probe_package.probe"], cwd=tmp_path, timeout=120)
    assert run.returncode == 3 and "REGISTERED" in run.stdout, run.stderr[-2000:]
