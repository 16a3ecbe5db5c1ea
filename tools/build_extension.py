"""Build the skyaddon extension zips (one per platform) with Blender's own extension CLI.

Steps, each skipped when its output is already up to date:

1. download every third-party wheel named in ``blender_manifest.toml`` into ``wheels/``
   (for Blender 5.0's CPython 3.11, the platform the file name says; never committed);
2. build this repository's C extension as the wheel ``skyaddon_native`` (linux-x64 only,
   compiled here from ``kernels/_native/src``; other platforms fall back to NumPy);
3. ``blender_ext.py validate`` the source tree;
4. ``blender_ext.py build --split-platforms`` into ``dist/``.

Usage: ``python tools/build_extension.py [--validate-only] [--output-dir dist]``.
Prints one progress line per step; exits non-zero with a one-line reason on failure.
"""
import argparse
import glob
import importlib.util
import os
import re
import shutil
import subprocess
import sys
import tempfile
import tomllib

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MANIFEST = os.path.join(REPO_ROOT, "blender_manifest.toml")
WHEELS_DIR = os.path.join(REPO_ROOT, "wheels")
NATIVE_WHEEL_NAME = "skyaddon_native"
# A wheel file name: name-version(-build)?-python-abi-platform.whl (PEP 427).
WHEEL_RE = re.compile(
    r"^(?P<name>[^-]+)-(?P<version>[^-]+)(-\d[^-]*)?-(?P<python>[^-]+)-(?P<abi>[^-]+)-(?P<platform>[^-]+)\.whl$"
)


class BuildError(RuntimeError):
    """A step failed; the message is the one-line reason printed to the user."""


def step(message):
    print(f"[build-extension] {message}", flush=True)


def blender_ext_cli():
    """Path of blender_ext.py shipped inside the bpy wheel."""
    spec = importlib.util.find_spec("bpy")
    if spec is None or not spec.submodule_search_locations:
        raise BuildError("bpy is not installed; run `make setup` first")
    bpy_dir = list(spec.submodule_search_locations)[0]
    found = glob.glob(os.path.join(bpy_dir, "*", "scripts", "addons_core", "bl_pkg", "cli", "blender_ext.py"))
    if not found:
        raise BuildError(f"blender_ext.py not found inside {bpy_dir}")
    return sorted(found)[-1]


def read_manifest():
    with open(MANIFEST, "rb") as handle:
        return tomllib.load(handle)


def manifest_wheels(manifest):
    """(file name, parsed name parts) of every wheel the manifest bundles."""
    wheels = []
    for entry in manifest.get("wheels", []):
        filename = os.path.basename(entry)
        match = WHEEL_RE.match(filename)
        if not match:
            raise BuildError(f"manifest 'wheels': {entry!r} is not a wheel file name")
        wheels.append((filename, match.groupdict()))
    return wheels


def download_wheel(filename, parts):
    """Fetch exactly ``filename`` from the package index into wheels/."""
    requirement = f"{parts['name'].replace('_', '-')}=={parts['version']}"
    command = [sys.executable, "-m", "pip", "download", "--disable-pip-version-check", "-q",
               "--no-deps", "--only-binary=:all:", "--python-version", "3.11", "-d", WHEELS_DIR]
    if parts["platform"] != "any":
        command += ["--implementation", "cp"]
        for platform_tag in parts["platform"].split("."):
            command += ["--platform", platform_tag]
    command.append(requirement)
    result = subprocess.run(command, capture_output=True, text=True)
    if result.returncode != 0 or not os.path.exists(os.path.join(WHEELS_DIR, filename)):
        tail = (result.stderr or result.stdout).strip().splitlines()[-1:] or ["no output"]
        raise BuildError(f"could not download {filename}: {tail[0]}")


def native_sources():
    return sorted(glob.glob(os.path.join(REPO_ROOT, "kernels", "_native", "src", "*.[ch]")))


def build_native_wheel(filename, version):
    """Compile kernels/_native/src into the wheel ``skyaddon_native`` (modules ``_<name>``)."""
    target = os.path.join(WHEELS_DIR, filename)
    sources = native_sources()
    if os.path.exists(target) and all(os.path.getmtime(s) <= os.path.getmtime(target) for s in sources):
        return False
    if not any(s.endswith(".c") for s in sources):
        raise BuildError("no C sources in kernels/_native/src")
    with tempfile.TemporaryDirectory(prefix="skyaddon-native-wheel-") as work:
        package_dir = os.path.join(work, NATIVE_WHEEL_NAME)
        os.makedirs(package_dir)
        with open(os.path.join(package_dir, "__init__.py"), "w") as handle:
            handle.write('"""C hot loops of skyaddon\'s kernels (built from kernels/_native/src)."""\n')
        shutil.copytree(os.path.join(REPO_ROOT, "kernels", "_native", "src"),
                        os.path.join(work, "kernels", "_native", "src"))
        shutil.copy(os.path.join(REPO_ROOT, "setup.py"), os.path.join(work, "native_build.py"))
        with open(os.path.join(work, "setup.py"), "w") as handle:
            handle.write(
                "from setuptools import setup\n"
                "from native_build import native_extensions\n"
                f"setup(name={NATIVE_WHEEL_NAME!r}, version={version!r}, packages=[{NATIVE_WHEEL_NAME!r}],\n"
                f"      ext_modules=native_extensions({NATIVE_WHEEL_NAME!r}))\n"
            )
        # The compiled code needs only libc and libm; glibc's symbol versions make a
        # manylinux claim untrue without auditwheel, so the honest tag is linux_x86_64.
        result = subprocess.run(
            [sys.executable, "setup.py", "-q", "bdist_wheel", "--plat-name", "linux_x86_64",
             "--dist-dir", work],
            cwd=work, capture_output=True, text=True,
        )
        built = glob.glob(os.path.join(work, f"{NATIVE_WHEEL_NAME}-*.whl"))
        if result.returncode != 0 or not built:
            raise BuildError("building the native wheel failed: "
                             + (result.stderr.strip().splitlines() or ["no output"])[-1])
        if os.path.basename(built[0]) != filename:
            raise BuildError(f"native wheel came out as {os.path.basename(built[0])}, "
                             f"the manifest expects {filename}")
        os.makedirs(WHEELS_DIR, exist_ok=True)
        tmp_target = target + ".tmp"
        shutil.copy(built[0], tmp_target)
        os.replace(tmp_target, target)
    return True


def run_blender_ext(*args):
    command = [sys.executable, blender_ext_cli(), *args]
    result = subprocess.run(command, cwd=REPO_ROOT, capture_output=True, text=True)
    output = (result.stdout + result.stderr).strip()
    if result.returncode != 0:
        raise BuildError(f"blender_ext {args[0]} failed: " + " | ".join(output.splitlines()[-3:]))
    return output


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--validate-only", action="store_true", help="only run blender_ext validate")
    parser.add_argument("--output-dir", default=os.path.join(REPO_ROOT, "dist"))
    args = parser.parse_args(argv)
    try:
        manifest = read_manifest()
        os.makedirs(WHEELS_DIR, exist_ok=True)
        for filename, parts in manifest_wheels(manifest):
            if parts["name"] == NATIVE_WHEEL_NAME:
                if parts["version"] != manifest["version"]:
                    raise BuildError(f"manifest 'wheels': {filename} must carry version {manifest['version']}")
                if build_native_wheel(filename, manifest["version"]):
                    step(f"built {filename}")
            elif not os.path.exists(os.path.join(WHEELS_DIR, filename)):
                step(f"downloading {filename}")
                download_wheel(filename, parts)
        step("validating with blender_ext")
        run_blender_ext("validate", REPO_ROOT)
        if args.validate_only:
            step("valid")
            return 0
        os.makedirs(args.output_dir, exist_ok=True)
        step(f"building per-platform zips into {args.output_dir}")
        run_blender_ext("build", "--split-platforms", "--source-dir", REPO_ROOT, "--output-dir", args.output_dir)
        for path in sorted(glob.glob(os.path.join(args.output_dir, f"{manifest['id']}-{manifest['version']}-*.zip"))):
            step(f"wrote {os.path.relpath(path, REPO_ROOT)} ({os.path.getsize(path) / 1e6:.1f} MB)")
    except BuildError as error:
        print(f"build-extension: error: {error}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
