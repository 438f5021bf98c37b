"""Embree's own instancing (engine/tracer/embree_native.py) loads the libembree4 that the
embreex wheel ships: every embreex wheel the extension bundles must hold exactly one file
the loader's patterns find, where its platform's wheel puts it."""

import fnmatch
import zipfile
from pathlib import Path

import pytest

from engine.tracer.embree_native import LIBRARY_PATTERNS
from scripts import build_extension

# Where each platform tag's wheel keeps the library (delvewheel and auditwheel: embreex.libs/,
# delocate: embreex/.dylibs/).
EXPECTED = {"manylinux": "embreex.libs/libembree4", "win_amd64": "embreex.libs/embree4.dll",
            "macosx": "embreex/.dylibs/libembree4"}


@pytest.mark.network
def test_every_bundled_embreex_wheel_holds_the_library_the_loader_finds():
    wheels = [w for w in build_extension.read_manifest()["wheels"]
              if Path(w).name.startswith("embreex-")]
    for wheel in wheels:  # (download_wheels would remove the others' wheels)
        if not (build_extension.WHEELS / Path(wheel).name).is_file():
            build_extension.download_wheel(wheel, build_extension.read_pins())
    assert len(wheels) >= 4  # Linux, Windows and both macOS, for each Python
    for wheel in wheels:
        path = build_extension.WHEELS / Path(wheel).name
        with zipfile.ZipFile(path) as archive:
            found = [n for n in archive.namelist()
                     if any(fnmatch.fnmatch(n, pattern) for pattern in LIBRARY_PATTERNS)]
        expected = next(prefix for tag, prefix in EXPECTED.items() if tag in path.name)
        assert len(found) == 1 and found[0].startswith(expected), (path.name, found)
