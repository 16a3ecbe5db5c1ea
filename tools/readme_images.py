"""Re-render the README's images of the built-in scenes with the command-line renderer.

Each image is one ``python -m skyaddon render`` of a built-in scene at a quality level, the
same command a user types (the README prints it), so the pictures show what the defaults
give.  The PNG (display-referred) is copied into ``docs/images/`` under the README's name;
the run's report JSON is kept beside the render in ``--work`` (default ``out/readme``).

Usage: ``python tools/readme_images.py [--only NAME[,NAME...]] [--work DIR] [--list]``.
The final-quality image takes about 13 minutes on a 2-core CPU; the others under a minute
each.  Exits 1 with the failing command's status if a render fails, 2 on a bad option.
"""
import argparse
import os
import shutil
import subprocess
import sys
import time

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
IMAGES_DIR = os.path.join(REPO_ROOT, "docs", "images")

# README image name -> (scene preset, quality level, extra render options).
IMAGES = {
    "skyline-sunset-preview": ("skyline-sunset", "preview", []),
    "twilight-preview": ("twilight", "preview", []),
    "midday-preview": ("midday", "preview", []),
    "skyline-sunset-final": ("skyline-sunset", "final", []),
    # The cloud-field scenes, small (README, "Cloud fields").
    "cumulus-field-afternoon": ("cumulus-field-afternoon", "preview", ["--width", "480", "--height", "300"]),
    "stratocumulus-sunset": ("stratocumulus-sunset", "preview", ["--width", "480", "--height", "300"]),
    "cirrus-and-cumulus": ("cirrus-and-cumulus", "preview", ["--width", "480", "--height", "300"]),
}


def render(name, work_dir):
    scene, quality, extra = IMAGES[name]
    command = [sys.executable, "-m", "skyaddon", "render", "--scene", scene, "--quality", quality,
               "--out", work_dir, "--name", name, *extra]
    print(f"readme_images: {name}: {' '.join(command[1:])}", flush=True)
    started = time.perf_counter()
    status = subprocess.call(command, cwd=REPO_ROOT)
    if status != 0:
        print(f"readme_images: {name}: the render failed with exit status {status}", file=sys.stderr)
        return 1
    os.makedirs(IMAGES_DIR, exist_ok=True)
    shutil.copyfile(os.path.join(work_dir, f"{name}.png"), os.path.join(IMAGES_DIR, f"{name}.png"))
    print(f"readme_images: {name}: {time.perf_counter() - started:.0f} s -> docs/images/{name}.png", flush=True)
    return 0


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", default="", help="comma-separated image names (default: all)")
    parser.add_argument("--work", default=os.path.join(REPO_ROOT, "out", "readme"),
                        help="folder for the renders and their reports")
    parser.add_argument("--list", action="store_true", help="print the image names and exit")
    args = parser.parse_args(argv)
    if args.list:
        for name, (scene, quality, _) in IMAGES.items():
            print(f"{name}: --scene {scene} --quality {quality}")
        return 0
    names = [name for name in args.only.split(",") if name] or list(IMAGES)
    unknown = [name for name in names if name not in IMAGES]
    if unknown:
        print(f"--only: unknown image {unknown[0]!r} (one of {', '.join(IMAGES)})", file=sys.stderr)
        return 2
    for name in names:
        if render(name, args.work):
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
