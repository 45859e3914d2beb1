"""Build the depthkey Blender extension zip (``make addon``).

Blender's own extension builder (``bl_pkg/cli/blender_ext.py``, shipped inside the ``bpy`` package)
does the packing and validating; this script prepares what it packs:

1. stages ``blender_addon/`` (without this script) into ``build/addon/depthkey/``, with the node-group
   specs of ``nodes/`` (JSON + the pure-Python validator) in ``depthkey/nodes/``;
2. builds a depthkey wheel (``pip wheel --no-deps``) and downloads the wheels of the core's
   dependencies that Blender does not bundle (``pip download --no-deps --only-binary=:all:`` for
   CPython 3.11 manylinux x86-64), pinned to the versions installed next to this script's Python,
   the set the test suite runs against. numpy is bundled with Blender 4.2-5.0 (1.26), so the pins
   are the ones that run on numpy 1.26;
3. writes the ``wheels`` and ``platforms`` lists into the staged manifest;
4. runs ``blender_ext.py build`` and then ``blender_ext.py validate`` on the zip.

Nothing here imports ``bpy``; wheels are never committed (they live under ``build/``).

Usage::

    .venv/bin/python blender_addon/build_extension.py [--out-dir dist] [--core-only] [--offline]
"""

from __future__ import annotations

import argparse
import glob
import importlib.metadata as metadata
import importlib.util
import os
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent

#: Distributions every supported Blender (4.2 LTS, 4.5 LTS, 5.0) bundles in its own Python;
#: their wheels are left out (a second numpy would shadow or fight Blender's).
BLENDER_BUNDLED = frozenset(
    {"numpy", "requests", "certifi", "idna", "urllib3", "charset-normalizer", "zstandard", "cython"}
)
#: Blender platform -> the pip platform tags its wheels may carry (Blender 4.2+ needs glibc 2.28).
PLATFORMS = {
    "linux-x64": tuple(f"manylinux_2_{m}_x86_64" for m in range(28, 4, -1))
    + ("manylinux2014_x86_64", "manylinux2010_x86_64", "manylinux1_x86_64"),
}
PYTHON_VERSION = "3.11"


class BuildError(Exception):
    """A step of the build failed; the message says which and why."""


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def dependency_pins(root: str = "depthkey") -> dict[str, str]:
    """Installed versions of ``root``'s runtime dependencies (recursively, no extras), minus Blender's own."""
    from packaging.markers import default_environment
    from packaging.requirements import Requirement

    env = dict(default_environment(), extra="")
    pins: dict[str, str] = {}

    def walk(name: str) -> None:
        key = _norm(name)
        if key in pins:
            return
        try:
            dist = metadata.distribution(name)
        except metadata.PackageNotFoundError:
            raise BuildError(f"dependency {name!r} of depthkey is not installed in {sys.prefix} (run `make install`)") from None
        pins[key] = dist.version
        for text in dist.requires or []:
            req = Requirement(text)
            if req.marker is None or req.marker.evaluate(env):
                walk(req.name)

    walk(root)
    pins.pop(_norm(root))
    return {k: v for k, v in sorted(pins.items()) if k not in BLENDER_BUNDLED}


def blender_ext_script() -> Path:
    """Path of Blender's extension command line tool inside the installed ``bpy`` package."""
    spec = importlib.util.find_spec("bpy")
    if spec is None or not spec.submodule_search_locations:
        raise BuildError("Blender's bpy module is not installed (pip install 'depthkey[blender]')")
    base = Path(list(spec.submodule_search_locations)[0])
    found = sorted(glob.glob(str(base / "*" / "scripts" / "addons_core" / "bl_pkg" / "cli" / "blender_ext.py")))
    if not found:
        raise BuildError(f"{base}: no */scripts/addons_core/bl_pkg/cli/blender_ext.py in the bpy package")
    return Path(found[-1])


def _run(cmd: list[str], what: str) -> str:
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        tail = (proc.stderr.strip() or proc.stdout.strip()).splitlines()[-12:]
        raise BuildError(f"{what} failed (exit {proc.returncode}):\n  " + "\n  ".join(tail))
    return proc.stdout


def stage_sources(stage: Path) -> None:
    """Copy the add-on and the node specs into the staging folder (replacing it)."""
    if stage.exists():
        shutil.rmtree(stage)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "build_extension.py", "wheels", "tools")
    shutil.copytree(HERE, stage, ignore=ignore)
    specs = stage / "nodes"
    specs.mkdir()
    for path in sorted((REPO / "nodes").glob("*.json")) + [REPO / "nodes" / "validate.py"]:
        shutil.copy2(path, specs / path.name)


def fetch_wheels(wheels: Path, cache: Path, *, core_only: bool, offline: bool, platform: str) -> list[Path]:
    """Build the depthkey wheel and fetch the dependency wheels into ``wheels`` (via ``cache``)."""
    wheels.mkdir(parents=True, exist_ok=True)
    cache.mkdir(parents=True, exist_ok=True)
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check"]
    for old in cache.glob("depthkey-*.whl"):
        old.unlink()
    _run(pip + ["wheel", "--no-deps", "--quiet", "-w", str(cache), str(REPO)], "building the depthkey wheel")
    wanted = [next(cache.glob("depthkey-*.whl"))]
    if not core_only:
        pins = dependency_pins()
        missing = [f"{n}=={v}" for n, v in pins.items() if not _cached_wheel(cache, n, v)]
        if missing and offline:
            raise BuildError(f"--offline: wheels missing from {cache}: {', '.join(missing)}")
        if missing:
            _run(
                pip + ["download", "--no-deps", "--only-binary=:all:", "--quiet", "-d", str(cache),
                       *[a for tag in PLATFORMS[platform] for a in ("--platform", tag)], "--python-version", PYTHON_VERSION,
                       "--implementation", "cp", "--abi", "cp311", "--abi", "abi3", "--abi", "none"] + missing,
                "downloading the dependency wheels",
            )
        for name, version in pins.items():
            found = _cached_wheel(cache, name, version)
            if found is None:
                raise BuildError(f"no wheel for {name}=={version} in {cache} after pip download")
            wanted.append(found)
    for old in wheels.glob("*.whl"):
        old.unlink()
    out = []
    for src in wanted:
        dst = wheels / src.name
        try:
            os.link(src, dst)
        except OSError:
            shutil.copy2(src, dst)
        out.append(dst)
    return out


def _cached_wheel(cache: Path, name: str, version: str) -> Path | None:
    for path in cache.glob("*.whl"):
        dist, ver = path.name.split("-")[:2]
        if _norm(dist) == name and ver == version:
            return path
    return None


def write_manifest(stage: Path, wheels: list[Path], platform: str) -> dict:
    manifest = stage / "blender_manifest.toml"
    text = manifest.read_text()
    data = tomllib.loads(text)
    core = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["version"]
    if data["version"] != core:
        raise BuildError(f"{manifest.name}: version {data['version']} differs from pyproject.toml's {core}")
    listed = ",\n".join(f'  "./wheels/{w.name}"' for w in sorted(wheels))
    extra = f'\n# added by build_extension.py\nplatforms = ["{platform}"]\nwheels = [\n{listed},\n]\n'
    # top-level keys must come before the first [table]
    head, sep, tail = text.partition("\n[")
    manifest.write_text(head.rstrip("\n") + "\n" + extra + sep + tail)
    return data


def build(out_dir: Path, *, core_only: bool = False, offline: bool = False, platform: str = "linux-x64",
          build_dir: Path | None = None, cache_dir: Path | None = None) -> Path:
    """Build and validate the extension zip; return its path.

    ``build_dir`` holds the staged extension (default ``build/addon``), ``cache_dir`` the downloaded
    wheels kept between builds (default ``build/addon/wheel-cache``).
    """
    build_dir = build_dir or REPO / "build" / "addon"
    stage = build_dir / "depthkey"
    stage_sources(stage)
    wheels = fetch_wheels(stage / "wheels", cache_dir or REPO / "build" / "addon" / "wheel-cache",
                          core_only=core_only, offline=offline, platform=platform)
    data = write_manifest(stage, wheels, platform)
    out_dir.mkdir(parents=True, exist_ok=True)
    suffix = "-core-only" if core_only else ""
    zip_path = out_dir / f"{data['id']}-{data['version']}{suffix}-{platform}.zip"
    tool = blender_ext_script()
    _run([sys.executable, str(tool), "build", "--source-dir", str(stage), "--output-filepath", str(zip_path)],
         "blender_ext build")
    validate(zip_path)
    return zip_path


def validate(zip_path: Path) -> str:
    """Run Blender's extension validator on a zip (raises BuildError when it complains)."""
    return _run([sys.executable, str(blender_ext_script()), "validate", str(zip_path)], f"blender_ext validate {zip_path.name}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Build the depthkey Blender extension zip.")
    parser.add_argument("--out-dir", type=Path, default=REPO / "dist", help="where the zip goes (default: dist/)")
    parser.add_argument("--core-only", action="store_true",
                        help="bundle only the depthkey wheel (the dependencies must then be installed into Blender's Python by hand)")
    parser.add_argument("--offline", action="store_true", help="use only wheels already in build/addon/wheel-cache")
    parser.add_argument("--platform", default="linux-x64", choices=sorted(PLATFORMS))
    args = parser.parse_args(argv)
    try:
        zip_path = build(args.out_dir, core_only=args.core_only, offline=args.offline, platform=args.platform)
    except BuildError as exc:
        print(f"build_extension: error: {exc}", file=sys.stderr)
        return 1
    size = zip_path.stat().st_size / 2**20
    print(f"built and validated {zip_path} ({size:.0f} MiB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
