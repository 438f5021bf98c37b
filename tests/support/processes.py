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


def run_python(arguments, env=None, **kwargs):
    """subprocess.run of this interpreter with `arguments` ("-c", code or "-m", module, ...),
    from the repository root (or kwargs' cwd, which then comes first on the path for "-c");
    output captured as text unless kwargs say otherwise."""
    kwargs.setdefault("capture_output", True)
    kwargs.setdefault("text", True)
    kwargs.setdefault("cwd", REPO_ROOT)
    return subprocess.run([sys.executable, *arguments], env=repository_environment(env),
                          **kwargs)
