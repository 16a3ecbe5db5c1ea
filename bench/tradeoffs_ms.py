"""The multiple-scattering section of bench/tradeoffs.py: off / fast / accurate and the order
count, each against a converged accurate solution in the same bake, and the measured rows
([[multiple_scattering]] of kernels/data/measured_sky_errors.toml) that
``kernels.scene_needs.choose_sky_quality`` combines with the single-scattering rows.

Every bake here has the same single-scattering settings (32 wavelengths, 32 steps, the
fine table), so the difference between two bakes is the multiple-scattering part alone:
its error is measured relative to the *total* radiance of the converged bake, at the error
directions of :mod:`kernels.quality_model`.  Times: ``seconds_c`` the extra time of a
512×256 bake with the method's tables in memory, over the same bake with "off" (best of
two, slowest situation); ``seconds_tables`` the tables of a new atmosphere at 32
wavelengths (cold, the slower of two).
"""
import os
import sys
import time

BENCH_DIR = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(BENCH_DIR)
if REPO not in sys.path:
    sys.path.insert(0, REPO)

from kernels import common, quality_model, sky  # noqa: E402
from kernels.sky import ms_cache, ms_grid, multiple_scattering as ms, optical_depth  # noqa: E402
from kernels.sky.optics import build_optics  # noqa: E402
from tradeoffs_report import Section, Table, _fmt, _pareto_axes, _save_figure  # noqa: E402

BASE = dict(wavelengths=32, view_steps=32, table="fine")
# The converged accurate solution of this section: 20 altitudes x 96 sun offsets x 37 view zeniths
# x 33 azimuths (twice the default's sun offsets and azimuths), 12 Gauss nodes a side, 24 steps a piece, 12 orders plus the geometric tail,
# gathered on 192+32 x 64 rays with 48 steps a piece.  It costs a few minutes at 32 wavelengths.
REFERENCE = ms.Settings("accurate", table_size=ms_grid.TableSize(20, 96, 37, 33, 12, 24), max_order=12,
                        tolerance=0.0, gather_steps=48, gather_table=((192, 32), 64))
CANDIDATES = [("off", 8), ("fast", 8)] + [("accurate", n) for n in (2, 3, 4, 6, 8, 12)]


def _settings(method, orders):
    return quality_model.SkySettings(multiple_scattering=method, orders=orders, **BASE)


def _bake(model, sun_dir, arguments):
    optical_depth.clear_lut_cache()
    started = time.perf_counter()
    width, height = quality_model.ERROR_IMAGE_SIZE
    bake = sky.bake_equirect(model, sun_dir, width, height, **arguments)
    return time.perf_counter() - started, bake.image


def ms_section(args, context):
    model, situations = context["atmosphere"], context["situations"]
    pixel_count = 200 if args.quick else 600
    section = Section("Multiple scattering")
    arguments = _settings("off", 8).bake_arguments()
    started = time.perf_counter()
    references = {}
    for situation in situations:
        rows, cols = quality_model.reference_pixels(pixel_count, situation.sun_dir)
        # Its tables at 32 wavelengths are estimated above the bakes' default 4 GiB: half the
        # machine's memory instead (common.memory_limit_bytes).
        _, image = _bake(model, situation.sun_dir, dict(arguments, multiple_scattering=REFERENCE,
                                                        time_limit_s=float("inf"),
                                                        memory_limit_bytes=common.memory_limit_bytes()))
        reference = image[rows, cols].astype(float)
        references[situation.name] = (rows, cols, reference, quality_model.display_exposure(reference))
    print(f"multiple-scattering references: {time.perf_counter() - started:.1f} s")
    off_times = {s.name: min(_bake(model, s.sun_dir, arguments)[0] for _ in range(2)) for s in situations}
    optics = build_optics(model, arguments["wavelengths"])
    lut = optical_depth.column_lut(optics)
    model_rows = []
    for method, orders in CANDIDATES:
        settings = _settings(method, orders)
        ms_settings = settings.bake_arguments()["multiple_scattering"]
        table_seconds = 0.0
        if method != "off":
            for _ in range(1 if args.quick else 2):
                ms_cache.clear_memory()
                t0 = time.perf_counter()
                ms.tables(optics, ms_settings, lut)
                table_seconds = max(table_seconds, time.perf_counter() - t0)
        per, extra = {}, 0.0
        for situation in situations:
            rows, cols, reference, exposure = references[situation.name]
            seconds, image = min((_bake(model, situation.sun_dir, settings.bake_arguments()) for _ in range(2)),
                                 key=lambda item: item[0])
            extra = max(extra, seconds - off_times[situation.name])
            per[situation.name] = quality_model.sky_errors(image[rows, cols], reference, exposure)
        row = {"multiple_scattering": method, "orders": orders if method == "accurate" else 0,
               "seconds_c": round(max(extra, 0.0), 5), "seconds_tables": round(table_seconds, 4)}
        for key in ("relative_mean", "relative_p99", "relative_max", "delta_e_mean", "delta_e_max"):
            row[key] = float(f"{max(errors[key] for errors in per.values()):.5g}")
        for situation in situations:
            row[f"relative_max_{situation.name}"] = float(f"{per[situation.name]['relative_max']:.5g}")
            row[f"delta_e_max_{situation.name}"] = float(f"{per[situation.name]['delta_e_max']:.5g}")
        model_rows.append(row)
        print(f"multiple scattering {method} {orders}: rel max {row['relative_max']:.4g}, "
              f"{row['seconds_c']:.3f} s + tables {row['seconds_tables']:.2f} s", flush=True)
    section.results["model_rows"] = model_rows
    names = [s.name for s in situations]
    section.tables.append(Table(
        "Multiple scattering against the converged accurate solution (tables 20×96×37×33, 12 Gauss nodes "
        "a side, 24 steps a piece, 12 orders + tail; gather on 192+32 × 64 rays, 48 steps), all bakes with 32 "
        "wavelengths, 32 steps and the fine table, so only the multiple-scattering part differs; errors "
        "relative to the total radiance, worst situation; extra s: bake time over 'off', tables in memory; "
        "tables s: a new atmosphere's tables at 32 wavelengths",
        ["method", "orders", "extra s", "tables s", "rel mean", "rel max"] + [f"rel max {n}" for n in names]
        + ["ΔE00 max"],
        [[r["multiple_scattering"], r["orders"] or "—", _fmt(r["seconds_c"], "s"), _fmt(r["seconds_tables"], "s"),
          _fmt(r["relative_mean"], "pct"), _fmt(r["relative_max"], "pct")]
         + [_fmt(r[f"relative_max_{n}"], "pct") for n in names] + [_fmt(r["delta_e_max"], "de")]
         for r in model_rows]))
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, ax = plt.subplots(figsize=(6.5, 4.5))
    _pareto_axes(ax, [r["seconds_c"] + r["seconds_tables"] for r in model_rows], [r["relative_max"] for r in model_rows],
                 [f"{r['multiple_scattering']}{r['orders'] or ''}" for r in model_rows],
                 "multiple scattering: error against extra bake + table time", "relative error, max")
    section.plots.append((_save_figure(figure, "sky_multiple_scattering.png"),
                          "Multiple scattering: max relative error (worst situation) against the extra bake "
                          "time plus a new atmosphere's table time"))
    return section
