"""The headless command line of skyaddon: ``blender -c skyaddon render ...``.

The same :func:`main` serves the three headless entry points, which all end in
:func:`skyaddon.pipeline.run`:

* ``blender -c skyaddon render --scene skyline-sunset --quality preview --out out/``
  (registered with ``bpy.utils.register_cli_command`` by :func:`register_cli`);
* ``python -m skyaddon render ...`` with the ``bpy`` module (``skyaddon/__main__.py``);
* ``blender -b file.blend -P skyaddon/batch_render.py -- render ...`` for an existing .blend.

``render --cluster ADDRESS`` hands the same request to :func:`skyaddon.cluster.driver.run`
instead, which renders each frame as a task on a Ray cluster (with ``python -m skyaddon``:
Ray's workers are Python processes with the ``bpy`` module).

``main`` never raises and never calls ``sys.exit``: it returns 0 on success and a
non-zero code with a one-line ``skyaddon: error: <reason>`` on stderr otherwise
(2 for a bad command line, 1 for a failure while working), because Blender's
``-c`` turns the return value into the process exit status.
"""
import argparse
import sys

import bpy

from . import ranges

CLI_COMMAND_ID = "skyaddon"
EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_USAGE = 2

_cli_handle = None


class UsageError(Exception):
    """A command line that cannot be run; the message names the offending option."""


class _Parser(argparse.ArgumentParser):
    """argparse that raises instead of exiting, so Blender's process is never killed."""

    def error(self, message):
        raise UsageError(message)

    def exit(self, status=0, message=None):
        if message:
            print(message, file=sys.stderr, end="")
        raise _HelpExit(status)


class _HelpExit(Exception):
    def __init__(self, status):
        super().__init__(status)
        self.status = status


def _positive_int(text):
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {value}")
    return value


def _float(text):
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None


def parse_frames(text):
    """Sun elevations (degrees) of a sweep from ``--frames``.

    ``"20,10,5"`` lists them; ``"START:STOP:COUNT"`` spaces COUNT elevations evenly
    from START to STOP inclusive (``"20:-4:7"`` = 20, 16, ..., -4 degrees).
    """
    text = text.strip()
    low, high = ranges.FRAMES
    try:
        if ":" in text:
            start, stop, count = text.split(":")
            count = int(count)
            start, stop = float(start), float(stop)
            if not low <= count <= high:   # checked before the list is built
                raise argparse.ArgumentTypeError(f"expected sun elevations 'START:STOP:COUNT' with COUNT "
                                                 f"in [{low}, {high}], got {count}")
            if count == 1:
                return [start]
            return [start + (stop - start) * i / (count - 1) for i in range(count)]
        values = [float(part) for part in text.split(",") if part.strip()]
        if not values:
            raise ValueError
        if len(values) > high:
            raise argparse.ArgumentTypeError(f"expected at most {high} sun elevations, got {len(values)}")
        return values
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected sun elevations in degrees as 'E1,E2,...' or 'START:STOP:COUNT', got {text!r}"
        ) from None


def build_parser():
    parser = _Parser(
        prog="skyaddon",
        description="Headless skyaddon: build or open a scene, bake sky and clouds, render with Cycles.",
    )
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    commands.required = True

    render = commands.add_parser(
        "render",
        help="bake and render a built-in scene (or the open .blend) to PNG, EXR and JSON",
        description="Bake the sky and the clouds, set up Cycles and render. Writes "
                    "<name>.png, <name>.exr and <name>.json into --out.",
    )
    source = render.add_mutually_exclusive_group()
    source.add_argument("--scene", metavar="NAME",
                        help="built-in scene to build (see `skyaddon scenes`); default skyline-sunset, "
                             "or the open .blend's scene with --blend")
    source.add_argument("--blend", nargs="?", const="", default=None, metavar="FILE",
                        help="render a .blend: FILE is opened first; without FILE the open file "
                             "(what batch_render.py passes)")
    render.add_argument("--quality", default="preview", metavar="NAME",
                        help="quality preset of presets/quality (preview, final, reference)")
    render.add_argument("--out", default="out", metavar="DIR", help="output folder (created if missing)")
    render.add_argument("--name", metavar="BASENAME", help="output file name without extension "
                                                           "(default: the scene name)")
    render.add_argument("--device", default="CPU", type=str.upper, choices=("CPU", "GPU"),
                        help="Cycles device; GPU picks OptiX, CUDA, HIP, Metal or oneAPI from Cycles' preferences")
    render.add_argument("--width", type=_positive_int, metavar="PX", help="override the resolution width")
    render.add_argument("--height", type=_positive_int, metavar="PX", help="override the resolution height")
    render.add_argument("--samples", type=_positive_int, metavar="N", help="override the Cycles sample count")
    render.add_argument("--frames", type=parse_frames, metavar="ELEVATIONS",
                        help="sun sweep: one image per sun elevation in degrees, "
                             "'E1,E2,...' or 'START:STOP:COUNT'")
    render.add_argument("--time", metavar="START/END/STEP",
                        help="time-lapse: ISO 8601 local times and a duration step, e.g. "
                             "2026-06-21T19:30/2026-06-21T21:00/PT30S (or one time); needs --location; the "
                             "sun of every frame from NREL's SPA; the sky is baked only where it changes")
    render.add_argument("--location", metavar="LAT,LON|PLACE",
                        help="where the sun is seen: latitude,longitude in degrees (north, east positive) "
                             "or a place of presets/locations (new-york, london, tokyo, ...)")
    render.add_argument("--tz", metavar="ZONE",
                        help="IANA time zone of --time (America/New_York, Europe/Berlin, UTC; daylight "
                             "saving included); default: the place's")
    render.add_argument("--north-offset", type=_float, metavar="DEG", default=0.0,
                        help="scene azimuth of true north, clockwise (as the Sun Position add-on)")
    render.add_argument("--sun-elevation", type=_float, metavar="DEG", help="override the sun elevation")
    render.add_argument("--sun-azimuth", type=_float, metavar="DEG",
                        help="override the sun azimuth (clockwise from north, as the Sun Position add-on)")
    render.add_argument("--voxel-size", type=_float, metavar="M",
                        help="override every cloud's voxel size in metres, the clouds of "
                             "cloud fields included")
    render.add_argument("--no-clouds", action="store_true", help="render without clouds")
    render.add_argument("--camera", choices=("scene", "panorama"), default="scene",
                        help="'panorama' swaps in an equirectangular camera at the scene camera's place")
    render.add_argument("--emissive-preview", action="store_true",
                        help="the fast emissive self-lighting approximation of the clouds (biased)")
    render.add_argument("--seed", type=int, default=None, help="override every cloud's noise seed and every cloud field's seed (its "
                             "positions, sizes and noise)")
    render.add_argument("--save-blend", metavar="FILE",
                        help="also save the assembled scene (baked, set up) as a .blend")
    render.add_argument("--cache", metavar="DIR",
                        help="bake cache folder (sky tables, cloud VDBs by content hash), e.g. one folder "
                             "shared by the machines of a cluster; default: the add-on's user cache")
    render.add_argument("--sky-texture-width", type=_positive_int, metavar="PX",
                        help="override the sky texture width (height = width/2)")

    render.add_argument("--sky-tolerance", type=_float, metavar="FRACTION",
                        help="allowed relative sky error (0.01 = 1 %%): the cheapest measured sky settings "
                             "within it, and atmosphere species whose effect is below it left out; "
                             "0 = converged defaults")

    render.add_argument("--aerial-perspective", type=str.lower, choices=tuple(m.lower() for m in ranges.AERIAL_MODES),
                        default=None, metavar="auto|on|off",
                        help="the air between the camera and the scene: auto (on when the farthest visible "
                             "geometry is hazed by more than the scene's tolerance, 5 %% by default), on, off; "
                             "default: the scene's setting (auto)")

    cluster = render.add_argument_group("rendering on a Ray cluster (each frame a task)")
    cluster.add_argument("--cluster", metavar="ADDRESS",
                         help="'local' starts a Ray cluster on this machine (one worker per "
                              "--threads-per-worker cores); HOST:PORT joins a running one")
    cluster.add_argument("--workers", type=_positive_int, metavar="N",
                         help="with --cluster local: the number of worker processes (default: cores / threads)")
    cluster.add_argument("--threads-per-worker", type=_positive_int, metavar="T",
                         help="with --cluster: Cycles threads (and cores reserved) per frame; default 1")
    cluster.add_argument("--tasks-per-worker", type=_positive_int, metavar="N",
                         help="with --cluster: a worker process is replaced by a fresh one after N tasks, "
                              "so Blender's memory never creeps up over a long job; default 10")
    cluster.add_argument("--resume", action="store_true",
                         help="with --cluster: skip frames whose outputs exist and match the request hash "
                              "recorded in the previous <name>.json")

    commands.add_parser("scenes", help="list the built-in scenes")
    return parser


def parse_args(argv):
    """Parse ``argv`` (without the program name) into a namespace; raises :class:`UsageError`."""
    args = build_parser().parse_args(list(argv))
    if args.command == "render":
        try:   # the ranges of skyaddon.ranges, the same the pipeline and the panel use
            if args.voxel_size is not None:
                ranges.check("voxel_size_m", args.voxel_size, "--voxel-size")
            if args.seed is not None:
                ranges.check("seed", args.seed, "--seed")
        except ValueError as exc:
            raise UsageError(str(exc)) from None
        _check_cluster_options(args)
        args.sun_frames, args.place = time_lapse_frames(args)
    return args


def _check_cluster_options(args):
    if args.cluster is None:
        for option, given in (("--workers", args.workers is not None), ("--resume", args.resume),
                              ("--threads-per-worker", args.threads_per_worker is not None),
                              ("--tasks-per-worker", args.tasks_per_worker is not None)):
            if given:
                raise UsageError(f"{option}: only with --cluster")
    elif not args.cluster.strip():
        raise UsageError("--cluster: expected 'local' or the head's HOST:PORT")
    elif args.workers is not None and args.cluster.strip() != "local":
        raise UsageError("--workers: only with --cluster local (a running cluster has its own workers)")


def time_lapse_frames(args):
    """(per-frame suns, the place) of ``--time/--location/--tz/--north-offset``; ((), None) without
    --time.  Every error names its option (a bad command line: exit status 2)."""
    from ..kernels import solar, sun_time

    if args.time is None:
        for option, value in (("--location", args.location), ("--tz", args.tz)):
            if value is not None:
                raise UsageError(f"{option}: only used with --time")
        return (), None
    for option, value in (("--frames", args.frames), ("--sun-elevation", args.sun_elevation),
                          ("--sun-azimuth", args.sun_azimuth)):
        if value is not None:
            raise UsageError(f"--time: cannot be combined with {option} (the time sets the sun)")
    if not args.location:
        raise UsageError("--location: required with --time: LAT,LON in degrees or a place ("
                         + ", ".join(sun_time.list_locations()) + ")")
    try:
        if "," in args.location:
            latitude, longitude = sun_time.parse_location(args.location, "--location")
            place = {"name": None, "latitude_deg": latitude, "longitude_deg": longitude, "altitude_m": 0.0,
                     "time_zone": None}
        else:
            place = sun_time.load_location(args.location.strip(), "--location")
        if args.tz is None and place["time_zone"] is None:
            raise ValueError("--tz: required with --location LAT,LON (an IANA name such as America/New_York)")
        zone = sun_time.time_zone(args.tz if args.tz is not None else place["time_zone"], "--tz")
        north = ranges.check_azimuth(args.north_offset, "--north-offset")
        times = sun_time.time_lapse(args.time, zone, "--time")
        elevations, azimuths = solar.sun_positions(place["latitude_deg"], place["longitude_deg"], times,
                                                   place["altitude_m"])
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    place = dict(place, time_zone=zone.key, north_offset_deg=north)
    frames = tuple({"sun_elevation_deg": float(e), "sun_azimuth_deg": float((a + north) % 360.0),
                    "time": t.isoformat()} for t, e, a in zip(times, elevations, azimuths))
    return frames, place


def main(argv=None):
    """Run one command line; returns the process exit status (0 = success)."""
    if argv is None:
        argv = sys.argv[1:]
    try:
        args = parse_args(argv)
    except _HelpExit as done:
        return done.status
    except UsageError as exc:
        print(f"skyaddon: error: {exc}", file=sys.stderr)
        return EXIT_USAGE

    if args.command == "scenes":
        from .scenes import list_scenes
        for name in list_scenes():
            print(name)
        return EXIT_OK

    from . import paths, pipeline
    if args.cluster is not None:
        return _render_on_cluster(args, argv)
    try:
        request = pipeline.RenderRequest.from_args(args, argv)
        with paths.cache_root(request.cache_dir):
            report = pipeline.run(request)
    except pipeline.PipelineError as exc:   # 2: bad input refused before any work; 1: a failure
        print(f"skyaddon: error: {exc}", file=sys.stderr)
        return exc.exit_status
    except Exception as exc:  # a bug or a Blender failure: still one line and a non-zero status
        print(f"skyaddon: error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    for path in report["outputs"]:
        print(f"skyaddon: wrote {path}")
    return EXIT_OK


def _render_on_cluster(args, argv):
    """``render --cluster``: every frame a task (:mod:`.cluster.driver`); 1 if any frame failed."""
    from . import pipeline
    from .cluster import driver
    try:
        report = driver.run(pipeline.RenderRequest.from_args(args, argv), cluster=args.cluster.strip(),
                            workers=args.workers, threads=args.threads_per_worker or 1, resume=args.resume,
                            tasks_per_worker=args.tasks_per_worker)
    except pipeline.PipelineError as exc:   # 2: bad input refused before any work; 1: a failure
        print(f"skyaddon: error: {exc}", file=sys.stderr)
        return exc.exit_status
    except Exception as exc:  # a bug or a Ray failure: still one line and a non-zero status
        print(f"skyaddon: error: {type(exc).__name__}: {' '.join(str(exc).split())}", file=sys.stderr)
        return EXIT_FAILURE
    failed = [frame for frame in report["frames"] if frame.get("status") == "failed"]
    for frame in failed:
        print(f"skyaddon: error: frame {frame['name']}: {frame['error']}", file=sys.stderr)
    if failed:
        print(f"skyaddon: error: {len(failed)} of {len(report['frames'])} frames failed", file=sys.stderr)
        return EXIT_FAILURE
    for path in report["outputs"]:
        print(f"skyaddon: wrote {path}")
    return EXIT_OK


def _execute(argv):
    """Callback of ``blender -c skyaddon ...``: Blender passes the arguments after the id."""
    return main(list(argv))


def register_cli():
    """Make ``blender -c skyaddon ...`` available; called by ``registration.register``."""
    global _cli_handle
    if _cli_handle is None:
        _cli_handle = bpy.utils.register_cli_command(CLI_COMMAND_ID, _execute)


def unregister_cli():
    """Undo :func:`register_cli`; safe to call when nothing is registered."""
    global _cli_handle
    if _cli_handle is not None:
        bpy.utils.unregister_cli_command(_cli_handle)
        _cli_handle = None
