"""Python subprocesses of the tests and scripts: a fresh interpreter (a fresh Blender, for
bpy) that imports this repository's packages (engine, tests.support, scripts) from its root,
as the tests themselves do."""

import os
import subprocess
import sys
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]


def repository_environment(env=None):
    """`env` (default: this process's environment) with the repository root first on
    PYTHONPATH."""
    env = dict(os.environ if env is None else env)
    paths = [str(REPO_ROOT)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    env["PYTHONPATH"] = os.pathsep.join(paths)
    return env


# bpy 4.2.0 (Blender as a Python module) crashes (SIGSEGV) after Python has finalised once
# any property with an update callback was registered (scene.lumina's passes have one):
# a static SpaceType destructor calls bpy_class_free, which takes the GIL of a finished
# interpreter. Blender itself exits through WM_exit first; bpy 5.0.1 does not crash.
# tests/blender/test_blender42.py reproduces it without Lumina. A "-c" child of such a bpy
# ends with this: Python's exit handlers, the streams flushed, then _exit(0); a "-m" child
# runs its module through runpy first (RUN_MODULE), keeping the status it exits with.
EXIT_BEFORE_BPY_TEARDOWN = """
import atexit as _atexit, os as _os, sys as _sys
_atexit._run_exitfuncs()
_sys.stdout.flush()
_sys.stderr.flush()
_os._exit(globals().get("_status", 0))
"""
RUN_MODULE = """
import runpy as _runpy
try:
    _runpy.run_module({module!r}, run_name="__main__", alter_sys=True)
    _status = 0
except SystemExit as _exit:
    _status = _exit.code if isinstance(_exit.code, int) else int(_exit.code is not None)
"""


def bpy_crashes_at_exit():
    """Whether this environment's bpy is one whose module teardown crashes (bpy 4.x; read
    from its distribution's version, without importing bpy)."""
    from importlib import metadata

    try:
        return int(metadata.version("bpy").split(".")[0]) < 5
    except metadata.PackageNotFoundError:
        return False


def run_python(arguments, env=None, **kwargs):
    """subprocess.run of this interpreter with `arguments` ("-c", code or "-m", module, ...),
    from the repository root (or kwargs' cwd, which then comes first on the path for "-c");
    output captured as text unless kwargs say otherwise. A "-c" or "-m" child of a bpy
    whose teardown crashes ends before it (EXIT_BEFORE_BPY_TEARDOWN)."""
    kwargs.setdefault("capture_output", True)
    kwargs.setdefault("text", True)
    kwargs.setdefault("cwd", REPO_ROOT)
    arguments = list(arguments)
    if arguments[:1] == ["-m"] and bpy_crashes_at_exit():
        arguments[:2] = ["-c", RUN_MODULE.format(module=arguments[1])]
    if arguments[:1] == ["-c"] and bpy_crashes_at_exit():
        arguments[1] += EXIT_BEFORE_BPY_TEARDOWN
    return subprocess.run([sys.executable, *arguments], env=repository_environment(env),
                          **kwargs)
