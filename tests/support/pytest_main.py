"""`python -m tests.support.pytest_main ARGS`: pytest with ARGS, and the process's exit code
pytest's, even on a bpy whose teardown crashes after Python has finalised (bpy 4.x, once a
property with an update callback was registered: tests/support/processes.py). make
test-blender42 runs pytest this way; elsewhere it is plain pytest."""

import atexit
import os
import sys

import pytest

from .processes import bpy_crashes_at_exit


def main(arguments):
    status = int(pytest.main(arguments))
    if bpy_crashes_at_exit():
        atexit._run_exitfuncs()
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(status)
    return status


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
