"""Multiple-scattering benchmark: convergence, accuracy and speed (docs/NUMERICS.md, BENCHMARKS.md).

Sections (each prints a Markdown table and writes bench/out/sky_ms_<section>.json):

``--convergence``
    The accurate method against the Monte Carlo reference (tests/reference) at chosen
    directions, as the table size and the order count grow: it must approach the MC
    value to within the MC's own noise.  MC estimates are cached in bench/out/ (seeded).
``--accuracy``
    The default settings (accurate and fast) against a converged accurate solution
    (the largest table, 16 orders, 48 gather steps per piece) over sun zenith 0–90°, view
    zenith 0–89°, observers at 0, 1 and 10 km, ground albedo 0.1 and 0.3, plus twilight
    suns at −2°, −6° and −10°: median and max relative spectral radiance error; and the
    converged solution against the MC reference at a subset (6 directions × 4
    wavelengths per case).
``--grid SPEC [SPEC ...]``
    Table-size candidates, each SPEC a comma-separated list of changes to the default
    (``azimuth=17``, ``orders=6``, ``gsky=96,gground=16,gcols=32`` for the gather's table,
    ``gsteps=32``, any other ms_grid.TableSize field), in the bake of the default scene's
    three situations (the ``[meta.sky]`` of kernels/data/measured_sky_errors.toml; 12
    wavelengths, 32 view steps, the fine table) against a finer reference (20×96×37×33
    tables, 12 + 12 Gauss nodes, 24 steps, 12 orders, gathered on 192 + 32 × 64 rays with
    48 steps; its tables cached in bench/out/ms-cache): median and worst relative luminance
    error at 600 error directions, where the worst pixel lies (view zenith, azimuth from the
    sun), and the candidate's table CPU seconds at those wavelengths (phase matrices included
    the first time a grid is seen).
``--speed``
    The 512×256 bake with multiple scattering off / fast / accurate (tables cached:
    ``--repeats`` rounds of the three back to back, wall and CPU s, median and quartiles,
    and the ratio accurate/off per round; and cold), the accurate tables of a new
    atmosphere at 32 wavelengths (phase matrices cached, as for a new atmosphere in the
    same process, and in a new interpreter, nothing cached), and Blender 5.0's
    own Single and Multiple Scattering precompute in the same run (bench/sky.py's
    method), with the machine load.

    .venv/bin/python bench/sky_ms.py --speed          # about a minute
    .venv/bin/python bench/sky_ms.py --accuracy       # 10–30 minutes on 2 shared cores
    .venv/bin/python bench/sky_ms.py --convergence    # 20–60 minutes (MC)
"""
import argparse
import dataclasses
import importlib.util
import json
import os
import platform
import resource
import sys
import time

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO not in sys.path:  # a script in bench/, run as `python bench/sky_ms.py`
    sys.path.insert(0, REPO)

from kernels import atmosphere, sky  # noqa: E402
from kernels.sky import ms_cache, ms_grid, multiple_scattering as ms, optical_depth  # noqa: E402
from kernels.sky.optics import build_optics  # noqa: E402
from tests.reference import monte_carlo  # noqa: E402

OUT = os.path.join(REPO, "bench", "out")
WAVELENGTHS = np.linspace(360.0, 830.0, 32)[::6]          # 6 of the default 32 (each λ is independent)
CONVERGED_SIZE = ms_grid.TableSize(24, 48, 49, 33, 16, 32)
CONVERGED = ms.Settings("accurate", table_size=CONVERGED_SIZE, max_order=16, tolerance=0.0, gather_steps=48)
SIZES = {"8x12x13x7 q4 s8": ms_grid.TableSize(8, 12, 13, 7, 4, 8), "default": ms_grid.TableSize(),
         "16x28x37x13 q12 s24": ms_grid.TableSize(16, 28, 37, 13, 12, 24), "converged": CONVERGED_SIZE}
SUN_ZENITHS = (0.0, 30.0, 60.0, 75.0, 85.0, 90.0)
TWILIGHT = (-2.0, -6.0, -10.0)
ALTITUDES = (0.0, 1000.0, 10000.0)
ALBEDOS = (0.1, 0.3)


def load():
    return os.getloadavg()


def header():
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python "
          f"{platform.python_version()}, NumPy {np.__version__}; load average {load()[0]:.2f}")


def directions(count=150, horizon=30, seed=4):
    """Upper-hemisphere views: ``count`` uniform in solid angle, ``horizon`` at 80–89° zenith."""
    rng = np.random.default_rng(seed)
    cos_zenith = np.concatenate([rng.uniform(np.cos(np.radians(89.0)), 1.0, count),
                                 np.cos(np.radians(rng.uniform(80.0, 89.0, horizon)))])
    phi = rng.uniform(-np.pi, np.pi, cos_zenith.size)
    sin = np.sqrt(1.0 - cos_zenith ** 2)
    return np.stack([sin * np.cos(phi), sin * np.sin(phi), cos_zenith], axis=-1)


def radiance(model, views, sun, altitude, settings):
    return sky.spectral_radiance(model, WAVELENGTHS, views, sun, altitude, multiple_scattering=settings,
                                 time_limit_s=float("inf"))


def relative(values, reference):
    return np.abs(values / np.maximum(reference, 1e-30) - 1.0)


def mc_cached(name, model, views, sun, altitude, paths, seed, wavelengths=WAVELENGTHS[::2]):
    """Monte Carlo radiance (mean, standard error) cached in bench/out/mc_<name>.npz."""
    path = os.path.join(OUT, f"mc_{name}.npz")
    if os.path.isfile(path):
        data = np.load(path)
        if data["paths"] == paths and np.array_equal(data["views"], views):
            return data["mean"], data["error"]
    result = monte_carlo.radiance(model, wavelengths, views, sun, altitude, paths=paths, seed=seed)
    os.makedirs(OUT, exist_ok=True)
    np.savez(path, mean=result.radiance, error=result.standard_error, views=views, paths=paths)
    return result.radiance, result.standard_error


def mc_views():
    return np.array([sky.sun_direction(e, a) for e, a in [(90, 0), (10, 180), (30, 90), (2, 0), (5, 20), (45, 300)]])


MC_CASES = [  # (name, albedo, sun elevation, altitude)
    ("a03_s60_h0", 0.3, 60.0, 0.0), ("a01_s10_h0", 0.1, 10.0, 0.0), ("a03_s30_h10k", 0.3, 30.0, 10000.0),
    ("a01_s5_h1k", 0.1, 5.0, 1000.0), ("a03_sm4_h0", 0.3, -4.0, 0.0)]


def convergence(paths):
    base = atmosphere.load_preset("earth-clear")
    views = mc_views()
    rows = []
    for name, albedo, elevation, altitude in MC_CASES:
        model = base.with_ground_albedo(albedo)
        sun = sky.sun_direction(elevation, 0.0)
        started = time.perf_counter()
        mean, error = mc_cached(name, model, views, sun, altitude, paths, seed=17)
        mc_seconds = time.perf_counter() - started
        noise = float(np.median(error / mean))
        for label, size in SIZES.items():
            for orders in ((2, 3, 4, 6, 8, 16) if label == "default" else (16,)):
                settings = ms.Settings("accurate", table_size=size, max_order=orders, tolerance=0.0,
                                       gather_steps=48 if label == "converged" else ms.DEFAULT_GATHER_STEPS)
                value = sky.spectral_radiance(model, WAVELENGTHS[::2], views, sun, altitude,
                                              multiple_scattering=settings, time_limit_s=float("inf"))
                err = relative(value, mean)
                rows.append({"case": name, "size": label, "orders": orders, "median": float(np.median(err)),
                             "max": float(err.max()), "mc_noise_median": noise, "mc_seconds": mc_seconds})
                print(f"| {name} | {label} | {orders} | {np.median(err):.2%} | {err.max():.2%} | {noise:.2%} |",
                      flush=True)
        off = sky.spectral_radiance(model, WAVELENGTHS[::2], views, sun, altitude, multiple_scattering="off")
        err = relative(off, mean)
        rows.append({"case": name, "size": "off", "orders": 1, "median": float(np.median(err)), "max": float(err.max()),
                     "mc_noise_median": noise})
        print(f"| {name} | single scattering | 1 | {np.median(err):.2%} | {err.max():.2%} | {noise:.2%} |", flush=True)
    return rows


QUICK_CONVERGED = ms.Settings("accurate", table_size=ms_grid.TableSize(20, 96, 37, 33, 12, 24), max_order=12,
                              tolerance=0.0, gather_steps=48)


def accuracy(quick=False):
    """``quick``: 4 wavelengths, 100 + 20 directions, and the reference of bench/tradeoffs_ms.py
    (20×96×37×33 tables, 12 + 12 Gauss nodes, 24 steps, 12 orders + tail, 48 gather steps: twice
    the default's sun offsets and azimuths)."""
    global WAVELENGTHS
    reference_settings = CONVERGED
    if quick:
        WAVELENGTHS = np.linspace(360.0, 830.0, 32)[2::9]
        reference_settings = QUICK_CONVERGED
    base = atmosphere.load_preset("earth-clear")
    views = directions(100, 20) if quick else directions()
    rows = []
    for albedo in ALBEDOS:
        model = base.with_ground_albedo(albedo)
        for altitude in ALTITUDES:
            for zenith in SUN_ZENITHS + tuple(90.0 - e for e in TWILIGHT):
                sun = sky.sun_direction(90.0 - zenith, 0.0)
                reference = radiance(model, views, sun, altitude, reference_settings)
                row = {"albedo": albedo, "altitude_m": altitude, "sun_zenith_deg": zenith}
                for method in ("accurate", "fast", "off"):
                    err = relative(radiance(model, views, sun, altitude, method), reference)
                    row[method] = {"median": float(np.median(err)), "max": float(err.max()),
                                   "p95": float(np.percentile(err, 95))}
                rows.append(row)
                print(f"| {albedo} | {altitude:.0f} | {zenith:.0f} | {row['accurate']['median']:.2%} | "
                      f"{row['accurate']['max']:.2%} | {row['fast']['median']:.2%} | {row['fast']['max']:.2%} | "
                      f"{row['off']['median']:.1%} |", flush=True)
    return rows


GRID_WAVELENGTHS = np.linspace(360.0, 830.0, 12)
GRID_REFERENCE = ms.Settings("accurate", table_size=ms_grid.TableSize(20, 96, 37, 33, 12, 24), max_order=12,
                             tolerance=0.0, gather_steps=48, gather_table=((192, 32), 64))
SIZE_FIELDS = ("altitudes", "sun_zenith", "view_zenith", "azimuth", "quadrature", "steps")


def grid_settings(spec):
    """The accurate Settings of a --grid SPEC ("" is the default)."""
    changes = dict(item.split("=") for item in spec.split(",") if item)
    unknown = set(changes) - set(SIZE_FIELDS) - {"orders", "gsteps", "gsky", "gground", "gcols"}
    if unknown:
        raise SystemExit(f"--grid: unknown field(s) {sorted(unknown)} in {spec!r}")
    default = ms.Settings("accurate")
    size = dataclasses.replace(default.table_size, **{k: int(v) for k, v in changes.items() if k in SIZE_FIELDS})
    (sky_rows, ground_rows), columns = default.gather_table
    return dataclasses.replace(default, table_size=size, max_order=int(changes.get("orders", default.max_order)),
                               gather_steps=int(changes.get("gsteps", default.gather_steps)),
                               gather_table=((int(changes.get("gsky", sky_rows)), int(changes.get("gground", ground_rows))),
                                             int(changes.get("gcols", columns))))


def cpu_seconds():
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def grid(specs):
    from kernels import quality_model
    from kernels.sky import table

    model, situations = quality_model.measurement_situations()
    optics = build_optics(model, GRID_WAVELENGTHS)
    lut = optical_depth.column_lut(optics)
    cache = os.path.join(OUT, "ms-cache")
    base = dict(wavelengths=GRID_WAVELENGTHS, view_steps=32, table_zenith=(192, 32), table_azimuth=64,
                time_limit_s=float("inf"))
    references = {}
    for name, elevation, azimuth in situations:
        sun = sky.sun_direction(elevation, azimuth)
        rows, cols = quality_model.reference_pixels(600, sun)
        image = sky.bake_equirect(model, sun, 512, 256, multiple_scattering=GRID_REFERENCE, cache_dir=cache,
                                  **base).image
        references[name] = (sun, rows, cols, image[rows, cols].astype(float))
    out = []
    for spec in specs:
        settings = grid_settings(spec)
        ms_cache.clear_memory()
        cpu, started = cpu_seconds(), time.perf_counter()
        tables = ms.tables(optics, settings, lut, time_limit_s=float("inf"))
        row = {"spec": spec or "default", "tables_cpu_s": cpu_seconds() - cpu,
               "tables_wall_s": time.perf_counter() - started, "orders": tables.orders}
        for name, (sun, rows, cols, reference) in references.items():
            image = sky.bake_equirect(model, sun, 512, 256, multiple_scattering=settings, **base).image
            error = quality_model.relative_luminance_error(image[rows, cols], reference)
            worst = int(np.argmax(error))
            row[name] = {"median": float(np.median(error)), "max": float(error.max()),
                         "worst_zenith_deg": float((rows[worst] + 0.5) * 180.0 / 256),
                         "worst_azimuth_from_sun_deg": float(np.degrees(table.relative_azimuths(512, sun)[cols[worst]]))}
        out.append(row)
        print(f"| {row['spec']} | {row['orders']} | {row['tables_cpu_s']:.2f} | "
              + " | ".join(f"{row[n]['median']:.2%} / {row[n]['max']:.2%} at {row[n]['worst_zenith_deg']:.0f}°, "
                           f"{row[n]['worst_azimuth_from_sun_deg']:.0f}°" for n in references) + " |", flush=True)
    return out


def timed(function, repeats=3, cpu=None):
    """(best wall s, value); with a list ``cpu``, the best CPU s of this process (every thread) is
    appended to it (on a shared machine wall time measures the load as well)."""
    best, best_cpu, value = float("inf"), float("inf"), None
    for _ in range(repeats):
        started, cpu_started = time.perf_counter(), cpu_seconds()
        value = function()
        best = min(best, time.perf_counter() - started)
        best_cpu = min(best_cpu, cpu_seconds() - cpu_started)
    if cpu is not None:
        cpu.append(best_cpu)
    return best, value


def blender_precompute():
    spec = importlib.util.spec_from_file_location("bench_sky", os.path.join(REPO, "bench", "sky.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return {kind: module.blender_precompute_seconds(kind) for kind in ("SINGLE_SCATTERING", "MULTIPLE_SCATTERING")}


def _stats(values):
    values = np.asarray(values, dtype=float)
    return {"median": float(np.median(values)), "min": float(values.min()), "max": float(values.max()),
            "q1": float(np.percentile(values, 25)), "q3": float(np.percentile(values, 75))}


NEW_PROCESS_TABLES = """
import json, os, resource, sys, time
sys.path.insert(0, {repo!r})
import numpy as np
from kernels import atmosphere
from kernels.sky import multiple_scattering as ms, optical_depth
from kernels.sky.optics import build_optics
optics = build_optics(atmosphere.load_preset("earth-clear"), np.linspace(360.0, 830.0, 32))
lut = optical_depth.column_lut(optics)
usage = resource.getrusage(resource.RUSAGE_SELF)
cpu, started = usage.ru_utime + usage.ru_stime, time.perf_counter()
tables = ms.tables(optics, {settings!r}, lut)
usage = resource.getrusage(resource.RUSAGE_SELF)
print(json.dumps({{"wall_s": time.perf_counter() - started, "cpu_s": usage.ru_utime + usage.ru_stime - cpu,
                  "orders": tables.orders, "load": os.getloadavg()[0]}}))
"""


def new_process_tables(settings="accurate"):
    """A new atmosphere's tables at 32 wavelengths in a fresh interpreter (nothing cached: the
    phase matrices, the allocator and the BLAS threads start cold), timed inside it."""
    import subprocess
    code = NEW_PROCESS_TABLES.format(repo=REPO, settings=settings)
    done = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def speed(repeats=15, sun_offsets=None):
    """Warm bakes: per sun, ``repeats`` rounds of off / fast / accurate back to back (the load's
    drift hits the three alike), each wall and CPU s; the ratio accurate/off per round, its
    median and spread.  Then a new atmosphere's tables (same process: the phase matrices
    cached; a new process: nothing cached) and Blender's precompute."""
    model = atmosphere.load_preset("earth-clear")
    methods = ("off", "fast", "accurate")
    if sun_offsets:
        accurate = dataclasses.replace(ms.Settings("accurate"), table_size=dataclasses.replace(
            ms_grid.TableSize(), sun_zenith=int(sun_offsets)))
    else:
        accurate = ms.Settings("accurate")
    chosen = {"off": "off", "fast": "fast", "accurate": accurate}
    results = {"load_before": load(), "repeats": repeats, "accurate_settings": accurate.as_dict()}
    rows = []
    print("| sun | method | warm wall s median [q1–q3] | warm CPU s median | accurate/off wall, per round: median "
          "[q1–q3] (min–max) | CPU | cold s | load |")
    for elevation in (30.0, 3.0, -4.0):
        sun = sky.sun_direction(elevation, 250.0)
        for method in methods:
            sky.bake_equirect(model, sun, 512, 256, multiple_scattering=chosen[method])   # tables into memory
        wall = {m: [] for m in methods}
        cpu = {m: [] for m in methods}
        for _ in range(repeats):
            for method in methods:
                optical_depth.clear_lut_cache()
                started, cpu_started = time.perf_counter(), cpu_seconds()
                sky.bake_equirect(model, sun, 512, 256, multiple_scattering=chosen[method])
                wall[method].append(time.perf_counter() - started)
                cpu[method].append(cpu_seconds() - cpu_started)
        wall_ratio = np.array(wall["accurate"]) / np.array(wall["off"])
        cpu_ratio = np.array(cpu["accurate"]) / np.array(cpu["off"])
        for method in methods:
            def cold_bake():
                ms_cache.clear_memory()
                optical_depth.clear_lut_cache()
                return sky.bake_equirect(model, sun, 512, 256, multiple_scattering=chosen[method])
            cold, _ = timed(cold_bake, repeats=1 if method == "accurate" else 3)
            row = {"sun_elevation_deg": elevation, "method": method, "warm_wall_s": _stats(wall[method]),
                   "warm_cpu_s": _stats(cpu[method]), "cold_s": cold, "load": load()[0]}
            if method == "accurate":
                row["ratio_wall"], row["ratio_cpu"] = _stats(wall_ratio), _stats(cpu_ratio)
            rows.append(row)
            w, c = row["warm_wall_s"], row["warm_cpu_s"]
            ratio = (f"{np.median(wall_ratio):.2f}× [{np.percentile(wall_ratio, 25):.2f}–"
                     f"{np.percentile(wall_ratio, 75):.2f}] ({wall_ratio.min():.2f}–{wall_ratio.max():.2f}) | "
                     f"{np.median(cpu_ratio):.2f}× [{np.percentile(cpu_ratio, 25):.2f}–"
                     f"{np.percentile(cpu_ratio, 75):.2f}]") if method == "accurate" else "— | —"
            print(f"| {elevation:g}° | {method} | {w['median']:.3f} [{w['q1']:.3f}–{w['q3']:.3f}] | "
                  f"{c['median']:.3f} | {ratio} | {cold:.3f} | {load()[0]:.1f} |", flush=True)
    optics = build_optics(model, np.linspace(360.0, 830.0, 32))
    lut = optical_depth.column_lut(optics)
    # A new atmosphere with the same phase functions in the same process reuses the phase
    # matrices (they depend on the phases and the grid only); a new process starts cold.
    ms_cache.clear_memory()
    started, cpu = time.perf_counter(), cpu_seconds()
    tables = ms.tables(optics, accurate, lut)
    results["accurate_tables_32wl"] = {"wall_s": time.perf_counter() - started, "cpu_s": cpu_seconds() - cpu,
                                       "orders": tables.orders, "load": load()[0]}
    results["accurate_tables_32wl_new_process"] = new_process_tables(accurate.as_dict())
    ms_cache.clear_memory()
    started = time.perf_counter()
    ms.tables(optics, "fast", lut)
    results["fast_tables_32wl_s"] = time.perf_counter() - started
    results["bakes"] = rows
    results["blender"] = blender_precompute()
    results["load_after"] = load()
    print(json.dumps({k: v for k, v in results.items() if k != "bakes"}, indent=1, default=float))
    return results


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--convergence", action="store_true")
    parser.add_argument("--accuracy", action="store_true")
    parser.add_argument("--speed", action="store_true")
    parser.add_argument("--grid", nargs="*", metavar="SPEC", help="table-size candidates (see the module docstring; "
                                                                  "'' is the default)")
    parser.add_argument("--quick", action="store_true", help="--accuracy on 4 wavelengths, fewer directions and a "
                                                              "cheaper reference")
    parser.add_argument("--paths", type=int, default=200000, help="MC paths per direction and wavelength")
    parser.add_argument("--repeats", type=int, default=15, help="--speed: warm rounds per sun")
    parser.add_argument("--sun-offsets", type=int, default=None,
                        help="--speed: the accurate tables with this many sun-offset nodes (default: the default)")
    args = parser.parse_args()
    if args.repeats < 1:
        parser.error(f"--repeats: must be >= 1, got {args.repeats}")
    if args.sun_offsets is not None and args.sun_offsets < 2:
        parser.error(f"--sun-offsets: must be >= 2, got {args.sun_offsets}")
    header()
    os.makedirs(OUT, exist_ok=True)
    for name, enabled, function in (("speed", args.speed, lambda: speed(args.repeats, args.sun_offsets)),
                                    ("accuracy", args.accuracy, lambda: accuracy(args.quick)),
                                    ("convergence", args.convergence, lambda: convergence(args.paths)),
                                    ("grid", args.grid is not None, lambda: grid(args.grid or [""]))):
        if enabled:
            started = time.perf_counter()
            result = function()
            with open(os.path.join(OUT, f"sky_ms_{name}.json"), "w") as stream:
                json.dump({"result": result, "seconds": time.perf_counter() - started, "load": load()}, stream,
                          indent=1, default=float)


if __name__ == "__main__":
    main()
