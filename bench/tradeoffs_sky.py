"""The sky section of bench/tradeoffs.py: wavelengths, march steps, table and texture size,
EXR half floats, each against the converged reference, and the measured error table rows.

These are the single-scattering knobs: every bake here has multiple scattering off and the
reference is converged single scattering; bench/tradeoffs_ms.py measures the
multiple-scattering knobs on top (kernels.scene_needs.combined_rows adds the two)."""
import tempfile
import time
import os
import sys

BENCH_DIR = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(BENCH_DIR)
if REPO not in sys.path:  # a script in bench/, run as `python bench/tradeoffs.py` (not the add-on)
    sys.path.insert(0, REPO)

import numpy as np  # noqa: E402

from kernels import quality_model, scene_needs, sky  # noqa: E402
from kernels.sky import optical_depth  # noqa: E402
from tradeoffs_report import HALF_MIN_NORMAL, Section, Table, _fmt, _pareto_axes, _save_figure  # noqa: E402


# ----- sky ------------------------------------------------------------------------------
def _timed_sky_bake(model, sun_dir, settings, width, height, backend):
    optical_depth.clear_lut_cache()     # the LUT is part of a cold bake's cost
    started = time.perf_counter()
    bake = sky.bake_equirect(model, sun_dir, width, height, backend=backend, **settings.bake_arguments())
    return time.perf_counter() - started, bake


def _worst(per_situation):
    keys = ("relative_mean", "relative_p99", "relative_max", "delta_e_mean", "delta_e_max")
    return {key: max(errors[key] for errors in per_situation.values()) for key in keys}


def sky_section(args, context):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    model, situations = context["atmosphere"], context["situations"]
    width, height = quality_model.ERROR_IMAGE_SIZE
    pixel_count = 200 if args.quick else 600
    section = Section("Sky")
    refs = {}
    started = time.perf_counter()
    for situation in situations:
        rows, cols = quality_model.reference_pixels(pixel_count, situation.sun_dir)
        directions = quality_model.pixel_directions(rows, cols)
        reference = quality_model.reference_sky_rgb(model, situation.sun_dir, directions)
        refs[situation.name] = (rows, cols, reference, quality_model.display_exposure(reference))
    reference_seconds = time.perf_counter() - started
    print(f"sky references: {pixel_count} directions × {len(situations)} situations, {reference_seconds:.1f} s")

    # Is the reference converged?  Double its view and sun steps on a subset.
    check_rows = []
    for situation in situations[:1] if args.quick else situations:
        rows, cols, reference, exposure = refs[situation.name]
        subset = slice(0, 60)
        directions = quality_model.pixel_directions(rows[subset], cols[subset])
        wavelengths = np.linspace(360, 830, quality_model.REFERENCE_WAVELENGTH_COUNT)
        finer = sky.spectral_radiance(model, wavelengths, directions, situation.sun_dir, 0.0,
                                      view_steps=2 * quality_model.REFERENCE_VIEW_STEPS,
                                      sun_transmittance="direct",
                                      sun_steps=2 * quality_model.REFERENCE_SUN_STEPS, backend="numpy")
        from kernels import colour_space
        finer_rgb = finer @ colour_space.spectral_to_rgb_matrix(wavelengths).T
        errors = quality_model.sky_errors(reference[subset], finer_rgb, exposure)
        check_rows.append([situation.name, _fmt(errors["relative_max"], "pct"), _fmt(errors["delta_e_max"], "de")])
    section.tables.append(Table(
        "Reference convergence: reference (96 wavelengths, 256 view steps, 128 sun steps, no table, no LUT) "
        "against twice the steps, first 60 directions",
        ["situation", "rel max", "ΔE00 max"], check_rows))

    def measure(settings, backends=("c",), timing_situation=None, repeats=1):
        per, seconds = {}, {}
        for situation in situations:
            t_c, bake = _timed_sky_bake(model, situation.sun_dir, settings, width, height, "c")
            for _ in range(repeats - 1):   # best of `repeats`: the machine is shared
                t_c = min(t_c, _timed_sky_bake(model, situation.sun_dir, settings, width, height, "c")[0])
            seconds.setdefault("c", 0.0)
            seconds["c"] = max(seconds["c"], t_c)
            rows, cols, reference, exposure = refs[situation.name]
            per[situation.name] = quality_model.sky_errors(bake.image[rows, cols], reference, exposure)
        if "numpy" in backends:
            situation = timing_situation or situations[0]
            seconds["numpy"], _ = _timed_sky_bake(model, situation.sun_dir, settings, width, height, "numpy")
        return per, seconds

    # Error model: the grid of settings (C path), worst situation.
    if args.quick:
        grid = [(w, s, t) for w in (8, 16, 32) for s in (8, 16, 32) for t in ("small", "default")]
    else:
        grid = [(w, s, t) for w in (4, 6, 8, 12, 16, 24, 32, 48, 64) for s in (4, 8, 16, 32, 64, 128)
                for t in ("coarse", "small", "default", "fine")]
        # The finest table only where its accuracy can matter (enough wavelengths and steps).
        grid += [(w, s, "finest") for w in (24, 32, 48, 64) for s in (32, 64, 128)]
    model_rows = []
    started = time.perf_counter()
    for wavelengths, steps, table_name in grid:
        settings = quality_model.SkySettings(wavelengths, steps, table_name, "off")
        per, seconds = measure(settings, repeats=1 if args.quick else 2)
        worst = _worst(per)
        row = {"wavelengths": wavelengths, "view_steps": steps, "table": table_name,
               "seconds_c": round(seconds["c"], 5)}
        row.update({key: float(f"{value:.5g}") for key, value in worst.items()})
        for situation in situations:
            row[f"relative_max_{situation.name}"] = float(f"{per[situation.name]['relative_max']:.5g}")
            row[f"delta_e_max_{situation.name}"] = float(f"{per[situation.name]['delta_e_max']:.5g}")
        model_rows.append(row)
    print(f"sky error model: {len(grid)} settings × {len(situations)} situations, "
          f"{time.perf_counter() - started:.1f} s")
    section.results["model_rows"] = model_rows

    times = [row["seconds_c"] for row in model_rows]
    labels = [f"{r['wavelengths']}λ/{r['view_steps']}st/{r['table'][0]}" for r in model_rows]
    figure, (left, right) = plt.subplots(1, 2, figsize=(12, 4.5))
    front_rel = _pareto_axes(left, times, [r["relative_max"] for r in model_rows], labels,
                             "sky 512×256, C: max relative luminance error (worst situation)",
                             "relative error, max")
    front_de = _pareto_axes(right, times, [r["delta_e_max"] for r in model_rows], labels,
                            "sky 512×256, C: CIEDE2000 max (worst situation)", "ΔE00 max")
    section.plots.append((_save_figure(figure, "sky_pareto.png"),
                          "Sky: every setting of the grid (wavelengths λ / view steps / table c·s·d), "
                          "error against C bake time; red: the Pareto front"))
    columns = ["wavelengths", "view steps", "table", "C s", "rel mean", "rel max"] + \
              [f"rel max {s.name}" for s in situations] + ["ΔE00 mean", "ΔE00 max"]

    def model_table_row(row):
        return [row["wavelengths"], row["view_steps"], row["table"], _fmt(row["seconds_c"], "s"),
                _fmt(row["relative_mean"], "pct"), _fmt(row["relative_max"], "pct")] + \
               [_fmt(row[f"relative_max_{s.name}"], "pct") for s in situations] + \
               [_fmt(row["delta_e_mean"], "de"), _fmt(row["delta_e_max"], "de")]

    section.tables.append(Table("Sky Pareto front, max relative luminance error against C time "
                                "(512×256, LUT rebuilt, worst of the three situations)", columns,
                                [model_table_row(model_rows[i]) for i in front_rel]))
    section.tables.append(Table("Sky Pareto front, CIEDE2000 max against C time", columns,
                                [model_table_row(model_rows[i]) for i in front_de]))
    choice_rows = []
    for tolerance in (0.002, 0.005, 0.01, 0.02, 0.05, 0.1):
        try:
            choice = scene_needs.choose_sky_quality(tolerance, measured=model_rows)
            choice_rows.append([_fmt(tolerance, "pct"), choice["wavelengths"], choice["view_steps"],
                                choice["table"], _fmt(choice["seconds"], "s"),
                                _fmt(choice["expected_error"], "pct")])
        except ValueError:
            choice_rows.append([_fmt(tolerance, "pct"), "—", "—", "—", "—", "unreachable"])
    section.tables.append(Table("choose_sky_quality(tolerance) on this run's table (metric relative_max, "
                                "ΔE00 max ≤ 1, worst of the three situations)",
                                ["tolerance", "wavelengths", "view steps", "table", "C s", "measured error"],
                                choice_rows))

    # One knob at a time, with NumPy and C times (NumPy timed at sunset).
    sweeps = [("wavelengths", [3, 4, 6, 8, 12, 16, 24, 32, 48, 64, 95] if not args.quick else [3, 8, 32, 95],
               lambda v: quality_model.SkySettings(v, 64, "default", "off")),
              ("view steps", [4, 8, 16, 32, 64, 128, 256] if not args.quick else [4, 16, 64],
               lambda v: quality_model.SkySettings(48, v, "default", "off")),
              ("table", list(quality_model.TABLE_SIZES) if not args.quick else ["coarse", "default"],
               lambda v: quality_model.SkySettings(48, 64, v, "off"))]
    figure, axes = plt.subplots(1, 3, figsize=(14, 4))
    for (knob, values, make), ax in zip(sweeps, axes):
        rows = []
        c_times, errors = [], []
        for value in values:
            settings = make(value)
            per, seconds = measure(settings, backends=("c", "numpy"))
            worst = _worst(per)
            c_times.append(seconds["c"])
            errors.append(worst["relative_max"])
            label = value if knob != "table" else \
                f"{value} {quality_model.TABLE_SIZES[value][0][0]}+{quality_model.TABLE_SIZES[value][0][1]}×" \
                f"{quality_model.TABLE_SIZES[value][1]}"
            rows.append([label, _fmt(seconds["numpy"], "s"), _fmt(seconds["c"], "s"),
                         _fmt(worst["relative_mean"], "pct"), _fmt(worst["relative_max"], "pct"),
                         _fmt(worst["delta_e_mean"], "de"), _fmt(worst["delta_e_max"], "de"),
                         max(per, key=lambda name: per[name]["relative_max"])])
        fixed = {"wavelengths": "64 view steps, default table", "view steps": "48 wavelengths, default table",
                 "table": "48 wavelengths, 64 view steps"}[knob]
        section.tables.append(Table(f"Sky, one knob: {knob} ({fixed}; 512×256)",
                                    [knob, "NumPy s", "C s", "rel mean", "rel max", "ΔE00 mean", "ΔE00 max",
                                     "worst situation"], rows))
        _pareto_axes(ax, c_times, errors, [str(v) for v in values], f"sky: {knob} ({fixed})",
                     "relative error, max")
    section.plots.append((_save_figure(figure, "sky_knobs.png"),
                          "Sky, one knob at a time: max relative luminance error against C time"))

    # Texture size: bilinear lookups of a small texture against the largest, at directions.
    default = quality_model.SkySettings(32, 32, "default", "off")
    sizes = [256, 512, 1024, 2048, 4096] if not args.quick else [256, 512, 1024, 2048]
    rng = np.random.default_rng(1)
    texture_rows = []
    per_size = {size: {} for size in sizes[:-1]}
    size_times = {size: {} for size in sizes}
    for situation in situations:
        cos_theta = rng.uniform(0.0, 1.0, 4000)
        phi = rng.uniform(-np.pi, np.pi, 4000)
        directions = np.stack([np.sqrt(1 - cos_theta ** 2) * np.cos(phi), np.sqrt(1 - cos_theta ** 2) * np.sin(phi),
                               cos_theta], axis=-1)
        near = quality_model.pixel_directions(*quality_model.reference_pixels(4000, situation.sun_dir))
        directions = np.concatenate([directions, near[1::10]])
        images = {}
        for size in sizes:
            t_c, bake = _timed_sky_bake(model, situation.sun_dir, default, size, size // 2, "c")
            size_times[size]["c"] = max(size_times[size].get("c", 0.0), t_c)
            if situation is situations[0]:
                size_times[size]["numpy"], _ = _timed_sky_bake(model, situation.sun_dir, default, size,
                                                               size // 2, "numpy")
            images[size] = bake.image
        reference = quality_model.sample_equirect_bilinear(images[sizes[-1]], directions)
        exposure = quality_model.display_exposure(reference)
        for size in sizes[:-1]:
            got = quality_model.sample_equirect_bilinear(images[size], directions)
            per_size[size][situation.name] = quality_model.sky_errors(got, reference, exposure)
    for size in sizes[:-1]:
        worst = _worst(per_size[size])
        texture_rows.append([f"{size}×{size // 2}", _fmt(size_times[size]["numpy"], "s"),
                             _fmt(size_times[size]["c"], "s"), _fmt(worst["relative_mean"], "pct"),
                             _fmt(worst["relative_p99"], "pct"), _fmt(worst["relative_max"], "pct"),
                             _fmt(worst["delta_e_mean"], "de"), _fmt(worst["delta_e_max"], "de")])
    texture_rows.append([f"{sizes[-1]}×{sizes[-1] // 2} (reference)", _fmt(size_times[sizes[-1]]["numpy"], "s"),
                         _fmt(size_times[sizes[-1]]["c"], "s"), "0", "0", "0", "0", "0"])
    section.results["texture_errors"] = {size: _worst(per_size[size]) for size in sizes[:-1]}
    section.tables.append(Table(
        f"Sky texture size: bilinear (Cycles Linear) lookups at 4 400 directions per situation "
        f"(4 000 uniform over the upper hemisphere, 400 within 15° of the sun) against the "
        f"{sizes[-1]}×{sizes[-1] // 2} texture; 32 wavelengths, 32 steps; worst situation",
        ["texture", "NumPy s", "C s", "rel mean", "rel p99", "rel max", "ΔE00 mean", "ΔE00 max"], texture_rows))
    figure, ax = plt.subplots(figsize=(6, 4))
    _pareto_axes(ax, [size_times[s]["c"] for s in sizes[:-1]],
                 [section.results["texture_errors"][s]["relative_max"] for s in sizes[:-1]],
                 [str(s) for s in sizes[:-1]], "sky texture width (interpolation error)", "relative error, max")
    section.plots.append((_save_figure(figure, "sky_texture.png"),
                          "Sky texture width: interpolation error against the largest texture, against C bake time"))

    # EXR float32 vs half: write + read back.
    exr_rows = []
    with tempfile.TemporaryDirectory() as folder:
        for situation in situations:
            _, bake = _timed_sky_bake(model, situation.sun_dir, default, 2048, 1024, "c")
            image = bake.image
            upper = image[: image.shape[0] // 2].reshape(-1, 3)
            exposure = quality_model.display_exposure(upper)
            for half in (False, True):
                path = os.path.join(folder, f"{situation.name}-{half}.exr")
                started = time.perf_counter()
                sky.write_exr(path, image, half=half)
                written = time.perf_counter() - started
                started = time.perf_counter()
                back = sky.read_exr(path)
                read = time.perf_counter() - started
                back_upper = np.asarray(back, dtype=np.float64)[: image.shape[0] // 2].reshape(-1, 3)
                errors = quality_model.sky_errors(back_upper, upper, exposure)
                subnormal = float(np.mean(np.abs(upper) < HALF_MIN_NORMAL))
                exr_rows.append([situation.name, "half" if half else "float32", f"{os.path.getsize(path) / 1e6:.2f}",
                                 _fmt(written, "s"), _fmt(read, "s"), _fmt(errors["relative_mean"], "sci"),
                                 _fmt(errors["relative_max"], "sci"), _fmt(errors["delta_e_max"], "sci"),
                                 _fmt(subnormal, "pct")])
    section.tables.append(Table(
        "EXR 2048×1024 (ZIP), float32 vs half, written and read back with kernels.exr; errors over the "
        "upper hemisphere's pixels against the in-memory image",
        ["situation", "pixel type", "MB", "write s", "read s", "rel mean", "rel max", "ΔE00 max",
         "values < 6.1e-5 (subnormal in half)"], exr_rows,
        "half: 11-bit significand (relative step 2⁻¹¹ ≈ 4.9e-4, rounding error ≤ 2.4e-4); values "
        "below 6.1e-5 are subnormal and lose relative precision."))
    section.results["reference_seconds"] = reference_seconds
    return section
