"""Command line for the cloud kernel.

    python -m kernels.clouds list
    python -m kernels.clouds bake --preset cumulus-humilis --size 800 --voxel 8 --seed 3 --out cloud.vdb
    python -m kernels.clouds bake --elements cloud.toml --voxel 4 --out cloud.vdb

A preset (or an ``--elements`` file with ``length_unit = "footprint"``) is scaled to
``--size`` metres and its base centre put at ``--center``; a file in metres is used as is.
Without ``--out`` the file goes to the cache folder, named by its content hash.
Prints the domain's voxels, the active voxels, the file size and the time.
"""
from __future__ import annotations

import argparse
import math
import sys

from .bake import DEFAULT_MEMORY_LIMIT_BYTES, bake_cloud
from .bricks import BakeTooLarge
from .presets import list_cloud_presets, load_cloud_preset, load_description_file


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m kernels.clouds", description=__doc__.split("\n\n")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    commands.add_parser("list", help="list the cloud presets")
    bake = commands.add_parser("bake", help="bake a cloud to an OpenVDB file")
    source = bake.add_mutually_exclusive_group(required=True)
    source.add_argument("--preset", help="preset name (see `list`)")
    source.add_argument("--elements", metavar="TOML", help="hand-made description file")
    bake.add_argument("--size", type=float, default=800.0, help="footprint size in metres (default 800)")
    bake.add_argument("--center", type=float, nargs=3, default=(0.0, 0.0, 1500.0), metavar=("X", "Y", "Z"),
                      help="world position of the cloud base centre in metres (default 0 0 1500)")
    bake.add_argument("--rotation-deg", type=float, default=0.0, help="rotation about +Z in degrees")
    bake.add_argument("--voxel", type=float, required=True, help="voxel size in metres")
    bake.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    bake.add_argument("--out", help="output .vdb (default: cache folder, named by content hash)")
    bake.add_argument("--cache-dir", help="cache folder (default $SKYADDON_CACHE_DIR/clouds)")
    bake.add_argument("--memory-limit-mib", type=float, default=DEFAULT_MEMORY_LIMIT_BYTES / 2 ** 20,
                      help="refuse bakes estimated above this (default %(default).0f MiB)")
    bake.add_argument("--backend", choices=("auto", "c", "numpy"), default="auto")
    bake.add_argument("--quiet", action="store_true", help="no progress line")
    return parser


def _progress(fraction, message):
    sys.stderr.write(f"\r{100.0 * fraction:5.1f}%  {message}\033[K")
    sys.stderr.flush()


def run_bake(args) -> int:
    if args.preset:
        description = load_cloud_preset(args.preset)
        unit = "footprint"
    else:
        description, unit = load_description_file(args.elements)
    if unit == "footprint":
        description = description.placed(center_m=args.center, size_m=args.size,
                                         rotation_z_rad=math.radians(args.rotation_deg))
    limit = int(args.memory_limit_mib * 2 ** 20)
    result = bake_cloud(description, voxel_size_m=args.voxel, seed=args.seed, out_path=args.out,
                        cache_dir=args.cache_dir, memory_limit_bytes=limit,
                        progress=None if args.quiet else _progress, backend=args.backend)
    if not args.quiet:
        sys.stderr.write("\n")
    print(f"file           {result.path}{'  (reused from cache)' if result.reused_cache else ''}")
    print(f"content hash   {result.content_hash}")
    print(f"voxels         {result.voxel_count:,} in the domain box, "
          f"{result.evaluated_voxel_count:,} evaluated ({result.brick_count:,} bricks of 8^3)")
    print(f"active voxels  {result.active_voxel_count:,} ({100.0 * result.active_fraction:.1f}% of the domain)")
    if result.bounds_min_m is not None:
        lo = ", ".join(f"{v:.1f}" for v in result.bounds_min_m)
        hi = ", ".join(f"{v:.1f}" for v in result.bounds_max_m)
        print(f"bounds         ({lo}) .. ({hi}) m")
    print(f"file size      {result.file_bytes:,} bytes ({result.file_bytes / 2 ** 20:.2f} MiB)")
    print(f"time           {result.seconds:.2f} s ({result.backend})")
    return 0


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.command == "list":
            for name in list_cloud_presets():
                print(name)
            return 0
        return run_bake(args)
    except BakeTooLarge as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 3
    except (ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
