"""Build the extension zips into dist/ with Blender's own blender_ext.py.

The source is staged without development files, scipy wheels (cp311 and cp313, never
numpy) are fetched into the stage for each platform (cached between builds), the stage's
manifest lists them, and blender_ext.py builds one zip per platform and validates it.

    python scripts/build_dist.py [--platform linux-x64 ...] [--out dist]
"""

from __future__ import annotations

import argparse
import glob
import os
import shutil
import subprocess
import sys
import zipfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCIPY = "scipy==1.15.3"
PYTHONS = ("311", "313")
# Blender platform → pip platform tags for the scipy wheel.
PLATFORMS = {
    "linux-x64": "manylinux_2_17_x86_64",
    "windows-x64": "win_amd64",
    "macos-arm64": "macosx_12_0_arm64",
    "macos-x64": "macosx_10_13_x86_64",
}
SOURCE_ENTRIES = (
    "__init__.py",
    "blender_manifest.toml",
    "settings.py",
    "blender_io.py",
    "ffmg_addon",
    "operators",
    "panels",
    "README.md",
    "LICENSE",
)
CACHE = os.environ.get("FFMG_WHEEL_CACHE", os.path.expanduser("~/.cache/ffmg-wheels/scipy"))


def blender_ext() -> str:
    import importlib.util

    spec = importlib.util.find_spec("bpy")  # locate the wheel without starting Blender
    if spec is None or not spec.origin:
        sys.exit("the bpy module is not installed (run make venv)")
    base = os.path.dirname(spec.origin)
    found = glob.glob(os.path.join(base, "*", "scripts", "addons_core", "bl_pkg", "cli", "blender_ext.py"))
    if not found:
        sys.exit("blender_ext.py not found in the bpy module")
    return found[0]


def fetch_wheels(platform: str) -> list[str]:
    os.makedirs(CACHE, exist_ok=True)
    tag = PLATFORMS[platform]
    paths = []
    for py in PYTHONS:
        pattern = os.path.join(CACHE, f"scipy-*-cp{py}-cp{py}-*{tag.split('_', 2)[-1] if 'linux' in tag else tag}*.whl")
        hits = sorted(glob.glob(pattern))
        if not hits:
            subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "pip",
                    "download",
                    "--quiet",
                    "--no-deps",
                    "--only-binary=:all:",
                    "--python-version",
                    py,
                    "--implementation",
                    "cp",
                    "--abi",
                    f"cp{py}",
                    "--platform",
                    tag,
                    "-d",
                    CACHE,
                    SCIPY,
                ],
                check=True,
            )
            hits = sorted(glob.glob(pattern))
        if not hits:
            sys.exit(f"no scipy wheel for cp{py} {platform} in {CACHE}")
        paths.append(hits[-1])
    return paths


def stage(platforms: list[str], stage_dir: str) -> None:
    shutil.rmtree(stage_dir, ignore_errors=True)
    os.makedirs(os.path.join(stage_dir, "wheels"))
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    for entry in SOURCE_ENTRIES:
        src = os.path.join(ROOT, entry)
        if os.path.isdir(src):
            shutil.copytree(src, os.path.join(stage_dir, entry), ignore=ignore)
        elif os.path.exists(src):
            shutil.copy2(src, stage_dir)
    wheels = []
    for platform in platforms:
        for wheel in fetch_wheels(platform):
            name = os.path.basename(wheel)
            if name.startswith("numpy"):
                sys.exit("refusing to bundle numpy: Blender ships its own")
            shutil.copy2(wheel, os.path.join(stage_dir, "wheels", name))
            wheels.append(f"./wheels/{name}")
    manifest = os.path.join(stage_dir, "blender_manifest.toml")
    with open(manifest, encoding="utf-8") as fh:
        text = fh.read()
    extra = "\nplatforms = [{}]\nwheels = [\n{}\n]\n".format(
        ", ".join(f'"{p}"' for p in platforms), "\n".join(f'  "{w}",' for w in wheels)
    )
    # Top-level keys must precede the first table.
    head, sep, tail = text.partition("\n[")
    with open(manifest, "w", encoding="utf-8") as fh:
        fh.write(head + extra + sep + tail)


def check_zip(path: str) -> None:
    with zipfile.ZipFile(path) as zf:
        names = zf.namelist()
    wheels = [n for n in names if n.endswith(".whl")]
    if any(os.path.basename(n).startswith("numpy") for n in wheels):
        sys.exit(f"{path} bundles numpy")
    for py in PYTHONS:
        if not any(f"cp{py}" in n and os.path.basename(n).startswith("scipy") for n in wheels):
            sys.exit(f"{path} lacks a cp{py} scipy wheel")
    if any(n.startswith("tests/") or "/tests/" in n for n in names):
        sys.exit(f"{path} contains the tests")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--platform", action="append", choices=sorted(PLATFORMS), help="default: all")
    parser.add_argument("--out", default=os.path.join(ROOT, "dist"))
    args = parser.parse_args()
    platforms = args.platform or list(PLATFORMS)
    tool = blender_ext()
    stage_dir = os.path.join(ROOT, "build", "stage")
    stage(platforms, stage_dir)
    os.makedirs(args.out, exist_ok=True)
    for old in glob.glob(os.path.join(args.out, "ffmg-*.zip")):
        if any(p.replace("-", "_") in old for p in platforms):
            os.remove(old)
    cmd = [sys.executable, tool, "build", "--source-dir", stage_dir, "--output-dir", args.out]
    cmd.append("--split-platforms")  # one zip per platform, each with only its own wheels
    subprocess.run(cmd, check=True)
    for platform in platforms:
        zips = glob.glob(os.path.join(args.out, f"ffmg-*-{platform.replace('-', '_')}.zip"))
        if not zips:
            sys.exit(f"no zip was built for {platform}")
        for path in zips:
            subprocess.run([sys.executable, tool, "validate", path], check=True)
            check_zip(path)
            print(f"built and validated {os.path.relpath(path, ROOT)}")


if __name__ == "__main__":
    main()
