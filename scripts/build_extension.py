"""`make extension`: Lumina's Blender extension, one zip per platform, in dist/.

1. The embreex wheels that blender_manifest.toml lists are downloaded into wheels/ (a build
   cache, gitignored) unless they are there: `pip download` of the version pinned in
   requirements-dev.txt, binary only, without dependencies (embreex's one dependency, numpy,
   is the numpy Blender ships).
2. Blender's own extension tool, blender_ext.py (shipped in the bpy module's bundled
   scripts), validates the manifest, builds with --split-platforms (one
   `lumina-<version>-<platform>.zip` per platform, each holding only its platform's wheels)
   and validates every zip it built.

Run it with the venv's Python (it needs bpy's files, not `import bpy`):
    .venv/bin/python -m scripts.build_extension [--output-dir dist]
"""

import argparse
import importlib.util
import re
import shutil
import subprocess
import sys
import tempfile
import tomllib
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MANIFEST = ROOT / "blender_manifest.toml"
REQUIREMENTS = ROOT / "requirements-dev.txt"
WHEELS = ROOT / "wheels"

# {distribution}-{version}(-{build})?-{python}-{abi}-{platform}.whl (PEP 427)
WHEEL_NAME = re.compile(r"^(?P<name>[^-]+)-(?P<version>[^-]+)(-\d[^-]*)?-(?P<python>[^-]+)"
                        r"-(?P<abi>[^-]+)-(?P<platform>[^-]+)\.whl$")


class BuildError(RuntimeError):
    """A build step failed; the message says what to do."""


def blender_ext_script():
    """blender_ext.py inside the installed bpy module (bpy/<version>/scripts/...), found
    without importing bpy."""
    spec = importlib.util.find_spec("bpy")
    if spec is None or not spec.submodule_search_locations:
        raise BuildError("bpy is not installed in this Python; run `make venv` and use "
                         ".venv/bin/python")
    bpy_dir = Path(next(iter(spec.submodule_search_locations)))
    found = sorted(bpy_dir.glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
    if not found:
        raise BuildError(f"Blender's extension tool blender_ext.py is not in {bpy_dir}; "
                         "reinstall bpy (`make venv`)")
    return found[-1]


def read_manifest(path=MANIFEST):
    with open(path, "rb") as handle:
        return tomllib.load(handle)


def pinned_version(package, path=REQUIREMENTS):
    """The version `package==X` pins in requirements-dev.txt."""
    for line in path.read_text().splitlines():
        name, _, version = line.split("#")[0].strip().partition("==")
        if name.strip().lower() == package.lower() and version:
            return version.strip()
    raise BuildError(f"{package} is not pinned (`{package}==X`) in {path.name}")


def wheel_fields(wheel):
    """The PEP 427 fields of a wheel path of the manifest ('./wheels/name.whl')."""
    match = WHEEL_NAME.match(Path(wheel).name)
    if match is None:
        raise BuildError(f"{wheel} in blender_manifest.toml is not a wheel file name")
    return match.groupdict()


def check_manifest_wheels(manifest):
    """Every wheel is under ./wheels/ and has the version requirements-dev.txt pins, so the
    extension ships the embreex the tests ran with."""
    wheels = manifest.get("wheels", [])
    if not wheels:
        raise BuildError("blender_manifest.toml lists no wheels; Lumina needs embreex's")
    for wheel in wheels:
        if not wheel.startswith("./wheels/"):
            raise BuildError(f"{wheel}: list wheels as ./wheels/<file>.whl in the manifest")
        fields = wheel_fields(wheel)
        pin = pinned_version(fields["name"])
        if fields["version"] != pin:
            raise BuildError(f"{wheel} is {fields['name']} {fields['version']} but "
                             f"requirements-dev.txt pins {pin}; make the two agree")
    return wheels


def pip_download_arguments(fields):
    """`pip download` arguments that fetch exactly the wheel with these tags."""
    python = fields["python"]  # cp311 -> 3.11
    version = f"{python[2]}.{python[3:]}"
    platform = fields["platform"].split(".")[0]  # a compressed tag set: the first one
    return ["--python-version", version, "--implementation", python[:2], "--abi",
            fields["abi"], "--platform", platform]


def download_wheels(wheels, log=print):
    """Download the manifest's wheels missing from wheels/; remove wheels it does not list
    (left by an older pin). Returns the names downloaded."""
    WHEELS.mkdir(exist_ok=True)
    wanted = {Path(w).name for w in wheels}
    for stale in sorted(set(p.name for p in WHEELS.glob("*.whl")) - wanted):
        log(f"removing wheels/{stale} (not in blender_manifest.toml)")
        (WHEELS / stale).unlink()
    downloaded = []
    for wheel in wheels:
        name = Path(wheel).name
        if (WHEELS / name).is_file():
            continue
        fields = wheel_fields(wheel)
        log(f"downloading {name}")
        with tempfile.TemporaryDirectory(dir=WHEELS) as scratch:
            command = [sys.executable, "-m", "pip", "download", "--quiet",
                       "--disable-pip-version-check", "--retries", "2", "--timeout", "30",
                       "--no-deps", "--only-binary=:all:",
                       *pip_download_arguments(fields), "--dest", scratch,
                       f"{fields['name']}=={fields['version']}"]
            result = subprocess.run(command, capture_output=True, text=True)
            got = sorted(Path(scratch).glob("*.whl"))
            if result.returncode != 0 or [p.name for p in got] != [name]:
                said = (result.stderr or result.stdout).strip().splitlines()
                raise BuildError(
                    f"could not download {name} from PyPI ({said[-1] if said else 'no wheel'}"
                    f"{'; got ' + ', '.join(p.name for p in got) if got else ''}). The "
                    "extension bundles embreex's wheels: `make extension` needs PyPI "
                    "once (as `make venv` does), then keeps them in wheels/; or put the "
                    "file there by hand")
            shutil.move(str(got[0]), WHEELS / name)
        downloaded.append(name)
    return downloaded


def blender_ext(*arguments):
    """Run blender_ext.py with this Python; its output, or a BuildError with it."""
    command = [sys.executable, str(blender_ext_script()), *map(str, arguments)]
    result = subprocess.run(command, capture_output=True, text=True, cwd=ROOT)
    output = (result.stdout + result.stderr).strip()
    if result.returncode != 0:
        raise BuildError(f"blender_ext.py {arguments[0]} failed:\n{output}")
    return output


def build(output_dir, log=print):
    """Download what is missing, validate, build, validate each zip. Returns the zips, one
    per platform of the manifest."""
    manifest = read_manifest()
    wheels = check_manifest_wheels(manifest)
    download_wheels(wheels, log)
    output_dir = Path(output_dir).resolve()
    output_dir.mkdir(parents=True, exist_ok=True)
    log(blender_ext("validate", ROOT))
    log(blender_ext("build", "--source-dir", ROOT, "--output-dir", output_dir,
                    "--split-platforms"))
    zips = []
    for platform in manifest["platforms"]:
        path = output_dir / (f"{manifest['id']}-{manifest['version']}-"
                             f"{platform.replace('-', '_')}.zip")
        if not path.is_file():
            raise BuildError(f"blender_ext.py built no {path.name}")
        log(blender_ext("validate", path))
        zips.append(path)
    return zips


def describe(path):
    """'name: size MB, wheels: ...' for the log."""
    with zipfile.ZipFile(path) as archive:
        wheels = [Path(n).name for n in archive.namelist() if n.endswith(".whl")]
    size = path.stat().st_size / 2**20
    return f"{path.name}: {size:.1f} MiB, wheels: {', '.join(wheels)}"


def main():
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--output-dir", default=str(ROOT / "dist"))
    args = parser.parse_args()
    try:
        zips = build(args.output_dir)
    except BuildError as error:
        print(f"make extension: {error}", file=sys.stderr)
        return 1
    for path in zips:
        print(describe(path))
    return 0


if __name__ == "__main__":
    sys.exit(main())
