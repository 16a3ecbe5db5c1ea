"""Command line: ``python -m kernels.sky bake|radiance ...`` (see ``--help``).

Errors are one line ``python -m kernels.sky: error: <option>: <reason>``; exit status 2
for bad input (refused before any work: values, paths, jobs over their time or memory
limit), 1 for a failure while working (:mod:`kernels.cli`).
"""
import argparse
import os
import sys

import numpy as np

from .. import atmosphere as atmosphere_module
from .. import artefacts, cli, common, limits, spectra
from ..exr import write_exr
from ..preetham import Preetham
from . import bake_equirect, geometry, multiple_scattering, spectral_radiance

PROG = "python -m kernels.sky"
AZIMUTH_HELP = ("sun azimuth in degrees, measured as Blender's Sun Position add-on does: clockwise "
                "from north (+Y) toward east (+X); 90 = east (+X), 180 = south (-Y), 270 = west (-X)")
# The kernels' field names → the options that set them (kernels.cli.rename_field).
OPTIONS = {"elevation_deg": "--sun-elevation", "azimuth_deg": "--sun-azimuth", "altitude_m": "--altitude",
           "wavelengths": "--wavelengths", "view_steps": "--view-steps", "width": "--size", "height": "--size",
           "density_multipliers": "--density", "ground_albedo": "--ground-albedo",
           "optical_depth_correction": "--optical-depth-correction", "turbidity": "--turbidity",
           "preset": "--preset", "view_dirs": "--view", "time_limit_s": "--time-limit-s",
           "memory_limit_bytes": "--memory-limit-mib"}


def _size(text):
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"must look like 2048x1024, got '{text}'") from None
    return width, height


def _multipliers(text):
    result = {}
    for item in filter(None, text.split(",")):
        name, _, value = item.partition("=")
        try:
            result[name.strip()] = cli.parse_number(value)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expects name=value pairs with finite numbers, got '{item}'") from None
    return result


def _atmosphere(args):
    if args.atmosphere is not None:
        path = cli.input_file(args.atmosphere, "--atmosphere")
        try:
            model = atmosphere_module.Atmosphere.from_toml(path)
        except (ValueError, OSError) as exc:
            raise cli.UsageError(f"--atmosphere: {exc}") from None
    else:
        try:
            model = atmosphere_module.load_preset(args.preset)
        except ValueError as exc:
            reason = str(exc).removeprefix("preset: ")
            raise cli.UsageError(f"--preset: {reason}; a file elsewhere is given with --atmosphere FILE") from None
    if args.density:
        model = model.with_density_multipliers(args.density)
    if args.ground_albedo is not None:
        model = model.with_ground_albedo(args.ground_albedo)
    if args.optical_depth_correction is not None:
        model = model.with_optical_depth_correction(args.optical_depth_correction)
    return model


def _common(parser):
    parser.add_argument("--preset", default="earth-clear",
                        help=f"atmosphere preset, a plain name ({', '.join(atmosphere_module.list_presets())})")
    parser.add_argument("--atmosphere", metavar="FILE",
                        help="atmosphere TOML file anywhere (instead of --preset)")
    parser.add_argument("--sun-elevation", type=cli.NUMBER, default=geometry.DEFAULT_SUN_ELEVATION_DEG,
                        help="sun elevation in degrees (-90 to 90; below 0 the sun has set)")
    parser.add_argument("--sun-azimuth", type=cli.NUMBER, default=geometry.DEFAULT_SUN_AZIMUTH_DEG,
                        help=AZIMUTH_HELP)
    parser.add_argument("--altitude", type=cli.NUMBER, default=0.0, help="observer altitude in metres")
    parser.add_argument("--wavelengths", type=cli.WHOLE, default=32,
                        help="number of wavelengths in 360-830 nm (1 to %d)" % limits.COUNT_LIMITS["wavelengths"][1])
    parser.add_argument("--view-steps", type=cli.WHOLE, default=32,
                        help="march steps per view ray (1 to %d)" % limits.COUNT_LIMITS["view_steps"][1])
    parser.add_argument("--density", type=_multipliers, default=None,
                        help="density multipliers, e.g. air=1,aerosol=3,ozone=1")
    parser.add_argument("--ground-albedo", type=cli.NUMBER, default=None)
    parser.add_argument("--optical-depth-correction", type=cli.NUMBER, default=None,
                        help="optical depth correction factor, an artistic scale of every optical depth (1 = off)")
    parser.add_argument("--backend", choices=("auto", "c", "numpy"), default="auto")
    parser.add_argument("--time-limit-s", type=cli.NUMBER, default=limits.DEFAULT_TIME_LIMIT_S,
                        help="refuse jobs estimated above this many seconds (default %(default).0f)")
    parser.add_argument("--memory-limit-mib", type=cli.NUMBER, default=None,
                        help="refuse jobs estimated above this memory (default: half the physical memory)")
    parser.add_argument("--multiple-scattering", choices=multiple_scattering.METHODS, default=None,
                        help="multiple scattering: off (single scattering only), fast (Hillaire 2020) or "
                             f"accurate (scattering orders); default: {multiple_scattering.DEFAULT_METHOD}")
    parser.add_argument("--cache-dir", default=None, metavar="FOLDER",
                        help="folder for the multiple-scattering tables' disk cache (default: memory only)")


def build_parser():
    parser = cli.Parser(prog=PROG, description="Physically based sky: bake equirect HDRs, query radiance.")
    commands = parser.add_subparsers(dest="command", required=True, parser_class=cli.Parser)
    bake = commands.add_parser("bake", help="bake an equirectangular OpenEXR (sky without the sun disc) "
                                            "plus a JSON of the matching sun lamp")
    _common(bake)
    bake.add_argument("--model", choices=("atmosphere", "preetham"), default="atmosphere")
    bake.add_argument("--turbidity", type=cli.NUMBER, default=3.0, help="Preetham turbidity (1.7-10)")
    bake.add_argument("--size", type=_size, default=(2048, 1024),
                      help="WIDTHxHEIGHT, e.g. 2048x1024 (at most %dx%d)" % (
                          limits.COUNT_LIMITS["texture_width"][1], limits.COUNT_LIMITS["texture_height"][1]))
    bake.add_argument("--working-space", default="Linear Rec.709",
                      choices=("Linear Rec.709", "Linear Rec.2020", "ACEScg"))
    bake.add_argument("--half", action="store_true", help="write 16-bit half floats")
    bake.add_argument("--out", required=True, metavar="FILE.exr",
                      help="output .exr path (the sun lamp JSON goes beside it: FILE.json)")
    radiance = commands.add_parser("radiance", help="spectral radiance (W m^-2 sr^-1 nm^-1) for view directions")
    _common(radiance)
    radiance.add_argument("--view", action="append", default=[], metavar="ELEV,AZ",
                          help="view direction as elevation,azimuth in degrees (azimuth as --sun-azimuth); "
                               "repeat for several")
    radiance.add_argument("--out", required=True, metavar="FILE", help="output .npy (N, W) or .json")
    return parser


def _limits(args):
    memory = None
    if args.memory_limit_mib is not None:
        memory = int(common.number(args.memory_limit_mib, "--memory-limit-mib", 0.0, low_open=True) * 2 ** 20)
    common.number(args.time_limit_s, "--time-limit-s", 0.0, low_open=True)
    return {"time_limit_s": args.time_limit_s, "memory_limit_bytes": memory}


def _bake(args):
    out = cli.output_path(args.out, "--out", (".exr",))
    sidecar = os.path.splitext(out)[0] + ".json"
    cli.output_path(sidecar, "--out", (".json",))
    sun_dir = geometry.sun_direction(args.sun_elevation, args.sun_azimuth)
    wavelengths = spectra.default_wavelengths_nm(args.wavelengths)
    model = Preetham(args.turbidity) if args.model == "preetham" else _atmosphere(args)
    width, height = args.size
    work = _limits(args)
    options = {"memory_limit_bytes": work["memory_limit_bytes"]} if work["memory_limit_bytes"] else {}
    result = bake_equirect(model, sun_dir, width, height, altitude_m=args.altitude,
                           wavelengths=wavelengths, view_steps=args.view_steps,
                           working_space=args.working_space, backend=args.backend,
                           time_limit_s=work["time_limit_s"], multiple_scattering=args.multiple_scattering,
                           cache_dir=args.cache_dir, **options)
    artefacts.remove_stale_temporaries(os.path.dirname(out))   # left by killed runs
    write_exr(out, result.image, half=args.half)
    common.write_json_atomic(sidecar, result.to_dict())
    print(f"wrote {args.out} ({width}x{height}, {result.seconds:.3f} s) and {sidecar}; sun strength "
          f"{result.sun.irradiance_w_m2:.3f} W/m^2, colour {tuple(round(c, 4) for c in result.sun.color_rgb)}")


def _radiance(args):
    out = cli.output_path(args.out, "--out", (".npy", ".json"))
    if not args.view:
        raise cli.UsageError("--view: give at least one ELEV,AZ direction")
    limits.count(len(args.view), "--view", "views")
    sun_dir = geometry.sun_direction(args.sun_elevation, args.sun_azimuth)
    wavelengths = spectra.default_wavelengths_nm(args.wavelengths)
    views = []
    for text in args.view:
        try:
            elevation, azimuth = (cli.parse_number(v) for v in text.split(","))
            views.append(geometry.sun_direction(elevation, azimuth))
        except ValueError:
            raise cli.UsageError(f"--view: expects ELEV,AZ in degrees (elevation in [-90, 90]), "
                                 f"got '{text}'") from None
    radiance = spectral_radiance(_atmosphere(args), wavelengths, np.array(views), sun_dir, args.altitude,
                                 view_steps=args.view_steps, backend=args.backend,
                                 multiple_scattering=args.multiple_scattering, cache_dir=args.cache_dir,
                                 **_limits(args))
    if out.lower().endswith(".json"):
        common.write_json_atomic(out, {"wavelengths_nm": wavelengths.tolist(), "views": args.view,
                                       "units": "W m^-2 sr^-1 nm^-1", "radiance": radiance.tolist()})
    else:
        with common.atomic_target(out, suffix=".npy") as temporary:
            np.save(temporary, radiance)
    print(f"wrote {args.out}: {radiance.shape[0]} directions x {radiance.shape[1]} wavelengths")


def main(argv=None):
    """Run one command line; returns the exit status (0, 1 failure, 2 bad input)."""
    return cli.run(PROG, build_parser(), argv, lambda args: _bake(args) if args.command == "bake"
                   else _radiance(args), OPTIONS)


if __name__ == "__main__":
    sys.exit(main())
