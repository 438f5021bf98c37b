"""The machine a benchmark ran on, for the first line of its tables."""

import os
import platform
import sys

import numpy as np


def machine_line():
    """CPU model, cores, Python, numpy, and bpy when this process has imported it."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as cpuinfo:
            for line in cpuinfo:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    bpy = sys.modules.get("bpy")
    blender = f", bpy {bpy.app.version_string}" if bpy is not None else ""
    return (f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}{blender}, "
            f"numpy {np.__version__}")
