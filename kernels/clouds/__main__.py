"""Command line for the cloud kernel.

    python -m kernels.clouds list
    python -m kernels.clouds bake --preset cumulus-humilis --size 800 --voxel 8 --seed 3 --out cloud.vdb
    python -m kernels.clouds bake --elements cloud.toml --voxel 4 --out cloud.vdb
    python -m kernels.clouds field --type cumulus --coverage 0.3 --region 20000x20000 --seed 1 --out field.json
    python -m kernels.clouds bake --field field.json --voxel 40 --out-dir DIR

A preset (or an ``--elements`` file with ``length_unit = "footprint"``) is scaled to
``--size`` metres and its base centre put at ``--center``; a file in metres is used as is.
Without ``--out`` the file goes to the cache folder, named by its content hash.
Prints the domain's voxels, the active voxels, the file size and the time.

``field`` generates a cloud field (:mod:`.population`) and writes it as JSON; ``bake
--field`` bakes it (:mod:`.field_bake`): one VDB per cloud under DIR/clouds/ (and merged
grids with ``--mode merged``) plus DIR/index.json.  With ``--camera``/``--look-at`` the
clouds outside the view or beyond ``--far`` are skipped and, without ``--voxel``, each
cloud's voxels are about one pixel at its nearest point in view.

Errors are one line ``python -m kernels.clouds: error: <option>: <reason>``; exit status 2
for bad input (values, paths, bakes over their memory or time limit, refused before any
work), 1 for a failure while working (:mod:`kernels.cli`).
"""
from __future__ import annotations

import math
import os
import sys
import time

from .. import cli, common, limits
from . import cloud_types
from .bake import DEFAULT_MEMORY_LIMIT_BYTES, bake_cloud
from .field_bake import bake_field, plan_field_bake
from .population import FieldSpec, generate_field, read_field, write_field
from .presets import list_cloud_presets, load_cloud_preset, load_description_file
from .visibility import PinholeCamera

PROG = "python -m kernels.clouds"
# The kernel's field names → the options that set them (kernels.cli.rename_field).
OPTIONS = {"voxel_size_m": "--voxel", "seed": "--seed", "size_m": "--size", "center_m": "--center",
           "rotation_z_rad": "--rotation-deg", "memory_limit_bytes": "--memory-limit-mib",
           "time_limit_s": "--time-limit-s", "preset": "--preset"}
# `field`: the FieldSpec's fields keep their names (coverage: …, region_size_m: …), so an
# error names the field the user reads in field.json as well as the option.
FIELD_OPTIONS = {"memory_budget": "--memory-budget-mib", "pixels_per_voxel": "--pixels-per-voxel"}


def build_parser():
    parser = cli.Parser(prog=PROG, description=__doc__.split("\n\n")[0])
    commands = parser.add_subparsers(dest="command", required=True, parser_class=cli.Parser)
    commands.add_parser("list", help="list the cloud presets")
    bake = commands.add_parser("bake", help="bake a cloud to an OpenVDB file")
    source = bake.add_mutually_exclusive_group(required=True)
    source.add_argument("--preset", help="preset name, a plain name (see `list`)")
    source.add_argument("--elements", metavar="FILE", help="hand-made description TOML file anywhere")
    source.add_argument("--field", metavar="FILE.json", help="a cloud field from `field` (needs --out-dir)")
    bake.add_argument("--size", type=cli.NUMBER, default=800.0, help="footprint size in metres (default 800)")
    bake.add_argument("--center", type=cli.NUMBER, nargs=3, default=(0.0, 0.0, 1500.0), metavar=("X", "Y", "Z"),
                      help="world position of the cloud base centre in metres (default 0 0 1500)")
    bake.add_argument("--rotation-deg", type=cli.NUMBER, default=0.0, help="rotation about +Z in degrees")
    bake.add_argument("--voxel", type=cli.NUMBER, help="voxel size in metres (> 0); a field with --camera: "
                      "about one pixel per voxel without it")
    bake.add_argument("--seed", type=cli.WHOLE, default=0,
                      help="noise seed, 0 to %d (default 0)" % limits.COUNT_LIMITS["seed"][1])
    bake.add_argument("--out", metavar="FILE.vdb", help="output .vdb (default: cache folder, named by content hash)")
    bake.add_argument("--cache-dir", help="cache folder (default $SKYADDON_CACHE_DIR/clouds)")
    bake.add_argument("--memory-limit-mib", type=cli.NUMBER, default=DEFAULT_MEMORY_LIMIT_BYTES / 2 ** 20,
                      help="refuse bakes estimated above this (default %(default).0f MiB)")
    bake.add_argument("--time-limit-s", type=cli.NUMBER, default=limits.DEFAULT_TIME_LIMIT_S,
                      help="refuse bakes estimated above this many seconds (default %(default).0f)")
    bake.add_argument("--backend", choices=("auto", "c", "numpy"), default="auto")
    bake.add_argument("--quiet", action="store_true", help="no progress line")
    fb = bake.add_argument_group("field bakes (--field)")
    fb.add_argument("--out-dir", help="folder for the field's VDBs and index.json")
    fb.add_argument("--camera", metavar="X,Y,Z", help="camera position (m): cull and size voxels for it")
    fb.add_argument("--look-at", metavar="X,Y,Z", help="point the camera looks at (m)")
    fb.add_argument("--fov-deg", type=cli.NUMBER, default=54.43,
                    help="horizontal field of view (default 54.43: a 35 mm lens on a 36 mm sensor)")
    fb.add_argument("--resolution", default="960x600", help="render size WxH in pixels (default 960x600)")
    fb.add_argument("--far", type=cli.NUMBER, default=60000.0, help="clouds beyond this distance (m) are left out")
    fb.add_argument("--pixels-per-voxel", type=cli.NUMBER, default=1.0)
    fb.add_argument("--memory-budget-mib", type=cli.NUMBER, default=4096.0,
                    help="grid memory for the whole field (default %(default).0f MiB)")
    fb.add_argument("--over-budget", choices=("coarsen", "refuse"), default="coarsen")
    fb.add_argument("--mode", choices=("per-cloud", "merged"), default="per-cloud")
    fb.add_argument("--threads", type=cli.WHOLE, default=2, help="clouds baked at once (default 2)")

    gen = commands.add_parser("field", help="generate a cloud field (JSON)")
    gen.add_argument("--type", action="append", metavar="NAME[:WEIGHT]",
                     help=f"cloud type, repeat for a mix ({', '.join(cloud_types.type_names())}); "
                          "default cumulus")
    gen.add_argument("--coverage", type=cli.NUMBER, default=0.3,
                     help="fraction of the region covered seen from below, 0-1 (default 0.3)")
    gen.add_argument("--region", default="20000x20000", help="region WxD in metres (each at most 50000)")
    gen.add_argument("--center", default="0,0", help="region centre X,Y in metres")
    gen.add_argument("--size-min", type=cli.NUMBER, help="smallest cloud size l = sqrt(area), m")
    gen.add_argument("--size-max", type=cli.NUMBER, help="largest cloud size (a deck's tile), m")
    gen.add_argument("--size-exponent", type=cli.NUMBER, default=1.7, help="b of n(l) ~ l^-b (default 1.7)")
    gen.add_argument("--spacing", type=cli.NUMBER, default=1.0, help="exclusion radius / footprint radius")
    gen.add_argument("--clustering", type=cli.NUMBER, default=0.0, help="0 uniform .. 1 clustered")
    gen.add_argument("--cluster-radius", type=cli.NUMBER, default=2000.0, help="cluster size (m)")
    gen.add_argument("--shear-tilt-deg", type=cli.NUMBER, default=0.0, help="tilt of the clouds with height")
    gen.add_argument("--shear-azimuth-deg", type=cli.NUMBER, default=90.0,
                     help="direction the tops lean to, clockwise from north (default 90 = east)")
    gen.add_argument("--base-altitude", action="append", metavar="TYPE=M", help="cloud base of a type (m)")
    gen.add_argument("--seed", type=cli.WHOLE, default=0)
    gen.add_argument("--out", required=True, metavar="FILE.json", help="field JSON to write")
    return parser


def _pair(text, option, sep="x"):
    parts = str(text).lower().replace(",", sep).split(sep)
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != 2:
        raise cli.UsageError(f"{option}: expected two numbers as A{sep}B, got {text!r}")
    return values


def _triple(text, option):
    try:
        values = tuple(float(p) for p in str(text).split(","))
    except ValueError:
        values = ()
    if len(values) != 3:
        raise cli.UsageError(f"{option}: expected X,Y,Z in metres, got {text!r}")
    return values


def _types(values):
    out = []
    for text in values or ["cumulus"]:
        name, _, weight = text.partition(":")
        try:
            out.append((name, float(weight) if weight else 1.0))
        except ValueError:
            raise cli.UsageError(f"--type: the weight of NAME:WEIGHT must be a number, got {text!r}") from None
    return tuple(out)


def _altitudes(values):
    out = []
    for text in values or []:
        name, separator, metres = text.partition("=")
        try:
            out.append((name, float(metres)))
        except ValueError:
            separator = ""
        if not separator:
            raise cli.UsageError(f"--base-altitude: expected TYPE=METRES, got {text!r}")
    return tuple(out)


def run_field(args) -> int:
    out = cli.output_path(args.out, "--out", (".json",))
    spec = FieldSpec(region_size_m=_pair(args.region, "--region"), region_center_m=_pair(args.center, "--center", ","),
                     types=_types(args.type), coverage=args.coverage, size_min_m=args.size_min,
                     size_max_m=args.size_max, size_exponent=args.size_exponent, spacing=args.spacing,
                     clustering=args.clustering, cluster_radius_m=args.cluster_radius,
                     shear_tilt_deg=args.shear_tilt_deg, shear_azimuth_deg=args.shear_azimuth_deg,
                     base_altitudes_m=_altitudes(args.base_altitude), seed=args.seed)
    started = time.perf_counter()
    field = generate_field(spec)
    write_field(field, out)
    print(f"file           {out}")
    print(f"clouds         {len(field.clouds)}")
    for name, info in field.summary["types"].items():
        print(f"  {name:20s} {info['clouds']:5d} clouds, coverage {info['coverage_expected']:.3f} "
              f"(asked {info['coverage_target']:.3f})")
    print(f"coverage       {field.summary['coverage_expected']:.3f} expected seen from below")
    print(f"time           {time.perf_counter() - started:.2f} s")
    return 0


def run_field_bake(args) -> int:
    if not args.out_dir:
        raise cli.UsageError("--out-dir: a field bake needs an output folder")
    path = cli.input_file(args.field, "--field")
    try:
        field = read_field(path)
    except ValueError as exc:
        raise cli.UsageError(f"--field: {path}: {exc}") from None
    camera = None
    if args.camera or args.look_at:
        if not (args.camera and args.look_at):
            raise cli.UsageError("--look-at: --camera and --look-at go together")
        width, height = _pair(args.resolution, "--resolution")
        camera = PinholeCamera.look_at(_triple(args.camera, "--camera"), _triple(args.look_at, "--look-at"),
                                       math.radians(args.fov_deg), (int(width), int(height)), args.far)
    budget = common.number(args.memory_budget_mib, "--memory-budget-mib", 0.0, low_open=True)
    if args.voxel is not None:
        common.number(args.voxel, "--voxel", 0.0, low_open=True)
    plan = plan_field_bake(field, voxel_size_m=args.voxel, camera=camera, pixels_per_voxel=args.pixels_per_voxel,
                           memory_budget_bytes=int(budget * 2 ** 20), over_budget=args.over_budget,
                           mode=args.mode)
    if plan.message:
        print(f"note: {plan.message}", file=sys.stderr)
    index = bake_field(field, args.out_dir, plan, mode=args.mode, threads=args.threads, backend=args.backend,
                       progress=None if args.quiet else _progress, field_path=os.path.abspath(path))
    if not args.quiet:
        sys.stderr.write("\n")
    r = index["report"]
    print(f"index          {os.path.join(os.path.abspath(args.out_dir), 'index.json')}")
    print(f"clouds         {r['clouds_in_field']} in the field: {r['baked']} baked, {r['reused']} reused, "
          f"{r['skipped_outside_view']} outside the view, {r['skipped_beyond_far']} beyond {args.far:g} m")
    if r["voxel_size_m"]:
        v = r["voxel_size_m"]
        print(f"voxels         {v['min']:g} .. {v['max']:g} m (median {v['median']:g} m), "
              f"{r['active_voxels']:,} active")
    print(f"files          {len(index['volumes'])} volume(s), {r['file_bytes'] / 2 ** 20:.1f} MiB ({args.mode})")
    print(f"time           {r['seconds']:.2f} s on {r['threads']} threads")
    print(f"peak memory    {r['peak_rss_bytes'] / 2 ** 20:.0f} MiB resident")
    return 0


def _progress(fraction, message):
    sys.stderr.write(f"\r{100.0 * fraction:5.1f}%  {message}\033[K")
    sys.stderr.flush()


def run_bake(args) -> int:
    if args.field is not None:
        return run_field_bake(args)
    if args.voxel is None:
        raise cli.UsageError("--voxel: required")
    out = cli.output_path(args.out, "--out", (".vdb",)) if args.out is not None else None
    memory = common.number(args.memory_limit_mib, "--memory-limit-mib", 0.0, low_open=True)
    common.number(args.time_limit_s, "--time-limit-s", 0.0, low_open=True)
    common.number(args.voxel, "--voxel", 0.0, low_open=True)
    if args.preset is not None:
        try:
            description = load_cloud_preset(args.preset)
        except ValueError as exc:
            reason = str(exc).removeprefix("preset: ")
            raise cli.UsageError(f"--preset: {reason}; a file elsewhere is given with --elements FILE") from None
        unit = "footprint"
    else:
        path = cli.input_file(args.elements, "--elements")
        try:
            description, unit = load_description_file(path)
        except (ValueError, OSError) as exc:
            raise cli.UsageError(f"--elements: {exc}") from None
    if unit == "footprint":
        description = description.placed(center_m=args.center, size_m=args.size,
                                         rotation_z_rad=math.radians(args.rotation_deg))
    result = bake_cloud(description, voxel_size_m=args.voxel, seed=args.seed, out_path=out,
                        cache_dir=args.cache_dir, memory_limit_bytes=int(memory * 2 ** 20),
                        progress=None if args.quiet else _progress, backend=args.backend,
                        time_limit_s=args.time_limit_s)
    if not args.quiet:
        sys.stderr.write("\n")
    print(f"file           {result.path}{'  (reused from cache)' if result.reused_cache else ''}")
    if result.cache_note:
        print(f"cache          {result.cache_note}")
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


def _run(args):
    if args.command == "list":
        for name in list_cloud_presets():
            print(name)
        return 0
    if args.command == "field":
        return run_field(args)
    return run_bake(args)


def main(argv=None) -> int:
    """Run one command line; returns the exit status (0, 1 failure, 2 bad input)."""
    return cli.run(PROG, build_parser(), argv, _run, {**OPTIONS, **FIELD_OPTIONS})


if __name__ == "__main__":
    sys.exit(main())
