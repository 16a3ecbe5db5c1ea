"""Speed ↔ accuracy of the sky and cloud kernels, against converged references computed here.

Prints tables, writes docs/TRADEOFFS.md and the plots in docs/images/tradeoffs/ (error
against wall time, the Pareto front marked) and, with ``--write-model``, the measured sky
error table kernels/data/measured_sky_errors.toml that
``kernels.scene_needs.choose_sky_quality`` reads.

    .venv/bin/python bench/tradeoffs.py                 # everything (~3-5 minutes on 2 cores)
    .venv/bin/python bench/tradeoffs.py --quick         # ~30 s, fewer settings; prints only (--doc writes)
    .venv/bin/python bench/tradeoffs.py --write-model   # also rewrite the measured table

Sections are functions ``section(args, context) -> Section``, one file each:
bench/tradeoffs_sky.py, bench/tradeoffs_ms.py, bench/tradeoffs_clouds.py and bench/tradeoffs_scene_needs.py;
bench/tradeoffs_report.py holds the report structure, the situations, Pareto fronts, plots
and output.  ``SECTIONS`` lists them.  A Cycles section lives in ``bench/tradeoffs_cycles.py`` (another engineer's):
if that file exists and defines ``cycles_section(args, context)``, it runs after them
(``--no-cycles`` skips it) and its tables and plots go into the same report.  ``context``
holds the situations, the atmosphere and the earlier sections' raw results.
"""
import argparse
import importlib
import os
import platform
import sys
import time

BENCH_DIR = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(BENCH_DIR)
if REPO not in sys.path:  # a script in bench/, run as `python bench/tradeoffs.py` (not the add-on)
    sys.path.insert(0, REPO)
if BENCH_DIR not in sys.path:  # the sections live beside this file
    sys.path.insert(0, BENCH_DIR)

import numpy as np  # noqa: E402

from kernels import common, quality_model, scene_needs  # noqa: E402
from tradeoffs_clouds import cloud_section  # noqa: E402
from tradeoffs_report import (DOC_PATH, WRITE_IMAGES, markdown, measured_sky, print_table,  # noqa: E402
                              scene_situations)
from tradeoffs_scene_needs import scene_needs_section  # noqa: E402
from tradeoffs_ms import ms_section  # noqa: E402
from tradeoffs_sky import sky_section  # noqa: E402


def findings(context):
    """Markdown bullets that read the measured numbers (regenerated with every run)."""
    results = context["results"]
    names = [s.name for s in context["situations"]]
    lines = ["## Findings", ""]
    rows = results.get("Sky", {}).get("model_rows", [])
    if rows:
        def cheapest(key, tolerance):
            within = [r for r in rows if r[key] <= tolerance]
            return min(within, key=lambda r: r["seconds_c"]) if within else None

        def describe(row):
            return f"{row['wavelengths']} wavelengths / {row['view_steps']} steps / {row['table']} table " \
                   f"({row['seconds_c']:.3f} s)"

        default = [r for r in rows if (r["wavelengths"], r["view_steps"], r["table"]) == (32, 32, "default")]
        if default:
            d = default[0]
            lines.append("* **Sky, the default quality** (32 wavelengths, 32 steps, default table): max relative "
                         "error " + ", ".join(f"{n} {100 * d[f'relative_max_{n}']:.2g} %" for n in names)
                         + f"; ΔE00 max {d['delta_e_max']:.2g}.")
        for tolerance in (0.01, 0.02, 0.05):
            parts = []
            for name in names + [None]:
                try:
                    choice = scene_needs.choose_sky_quality(tolerance, situation=name, measured=rows)
                    text = f"{choice['wavelengths']} wavelengths / {choice['view_steps']} steps / " \
                           f"{choice['table']} table ({choice['seconds']:.3f} s)"
                except ValueError:
                    text = "not reached"
                parts.append(f"{name or 'all three'}: {text}")
            lines.append(f"* **Sky, cheapest within {100 * tolerance:g} % max relative error and ΔE00 ≤ "
                         f"{scene_needs.MAX_DELTA_E:g}** (choose_sky_quality) — " + "; ".join(parts) + ".")
        within = [r for r in rows if r["relative_max_midday"] <= 0.05]
        if within:
            fewest = min(within, key=lambda r: (r["wavelengths"], r["delta_e_max_midday"]))
            lines.append(f"* Luminance alone is blind to colour: at midday {describe(fewest)} is within 5 % "
                         f"in luminance ({100 * fewest['relative_max_midday']:.2g} %) with ΔE00 max "
                         f"{fewest['delta_e_max_midday']:.2g}; hence the ΔE00 condition.")
        lines.append("* The twilight sky is what needs resolution: its error is in the Earth's shadow near the "
                     "antisolar horizon, a sharp feature in both view zenith and relative azimuth that the 2D "
                     "table interpolates; more view steps or wavelengths do not reduce it, the fine table "
                     "(192+32 rows × 64 columns) does.  Sunset and midday are limited by view steps and "
                     "wavelengths instead.")
    texture = results.get("Sky", {}).get("texture_errors", {})
    if texture:
        lines.append("* **Sky texture**: mean interpolation error " + ", ".join(
            f"{size}: {100 * e['relative_mean']:.2g} % (p99 {100 * e['relative_p99']:.2g} %)"
            for size, e in texture.items()) + ".  The max is set by the few directions whose bilinear "
                     "footprint straddles the horizon (sky on one side, ground on the other) or the aerosol "
                     "peak next to the sun; the camera-resolution rule (kernels.scene_needs.sky_texture_size) "
                     "asks 11 776 px for the default 1920 px camera, where 2048 already has a mean error "
                     "far below 1 %.")
    clouds = results.get("Clouds", {})
    voxel_rows = clouds.get("voxel size", [])
    if voxel_rows:
        ok = [r for r in voxel_rows if r["sigma_rms_relative"] <= 0.01]
        ok_t = [r for r in voxel_rows if r["transmittance_mean"] <= 0.01]
        lines.append("* **Cloud voxel size**: σt RMS within 1 % of σt_max from "
                     + (f"{ok[0]['value']} voxels across ({ok[0]['voxel_m']:.1f} m, {ok[0]['seconds_c']:.2f} s)"
                        if ok else "none measured")
                     + "; mean transmittance error ≤ 0.01 from "
                     + (f"{ok_t[0]['value']} voxels across ({ok_t[0]['voxel_m']:.1f} m, {ok_t[0]['seconds_c']:.2f} s)"
                        if ok_t else "none measured")
                     + f" (reference {clouds.get('reference voxels')}).  The RMS falls about linearly with the "
                       "voxel size: the edge of the cloud is a thin shell whose misplacement dominates.")
    octave_rows = clouds.get("fBm octaves", [])
    if len(octave_rows) > 2:
        ratios = [b["sigma_rms"] / a["sigma_rms"] for a, b in zip(octave_rows, octave_rows[1:])
                  if b["value"] == a["value"] + 1 and a["sigma_rms"] > 0]
        small = [r for r in octave_rows if r["transmittance_mean"] < 1e-3]
        lines.append(f"* **fBm octaves**: each added octave divides the σt RMS by about "
                     f"{1 / np.median(ratios):.2f} (median), close to 1/gain = 2: the error of stopping at k "
                     "octaves is the omitted tail, ∝ gainᵏ.  Octaves finer than the voxel still change the "
                     "point-sampled values (they alias), so they are not free to drop; the mean "
                     "transmittance error falls below 1e-3 from "
                     + (f"{small[0]['value']} octaves" if small else "no measured count") + ".")
    warp_rows = clouds.get("warp octaves", [])
    if warp_rows:
        by_value = {r["value"]: r for r in warp_rows}
        if 0 in by_value and 2 in by_value:
            share = 1.0 - by_value[0]["seconds_c"] / max(by_value[2]["seconds_c"], 1e-9)
            lines.append(f"* **Warp**: the preset's 2 warp octaves cost {100 * share:.0f} % of the C bake "
                         f"against none (noisy: the machine is shared); dropping them moves σt by "
                         f"{100 * by_value[0]['sigma_rms_relative']:.2g} % of σt_max RMS — a different cloud, "
                         "not a coarser one.")
    lines.append("")
    return lines


SECTIONS = [sky_section, ms_section, cloud_section, scene_needs_section]


def extra_sections(args):
    """The Cycles section, when bench/tradeoffs_cycles.py provides ``cycles_section``.

    A tradeoffs_cycles.py without it is a standalone script (its own report); it is not
    imported here (importing would load bpy for nothing)."""
    path = os.path.join(BENCH_DIR, "tradeoffs_cycles.py")
    if args.no_cycles or not os.path.isfile(path):
        return []
    with open(path, encoding="utf-8") as handle:
        if "def cycles_section(" not in handle.read():
            print("bench/tradeoffs_cycles.py has no cycles_section(args, context): it runs on its own "
                  "(.venv/bin/python bench/tradeoffs_cycles.py), not as a section of this report")
            return []
    module = importlib.import_module("tradeoffs_cycles")
    return [module.cycles_section]


DOC_HEADER = """# Speed ↔ accuracy trade-offs

Generated by `.venv/bin/python bench/tradeoffs.py{quick}` on {date} ({machine}; {cores} cores shared
with other engineers' jobs, so times are pessimistic; load average {load}).  Run time {seconds:.0f} s.
Every error is against a converged reference computed in the same run.

Situations: the default scene's atmosphere (presets/scenes/skyline-sunset.toml: earth-clear, aerosol ×1.5,
ground albedo 0.15, observer at sea level) with the sun at {situations}.

Sky metrics (`kernels/quality_model.py`): **relative error** = |Y − Y_ref| / max(Y_ref, 1 % of the
mean Y_ref) of the CIE luminance Y (below 1 % of the mean a pixel is displayed under 0.2 % of white,
where the absolute error is what shows; twilight's Earth shadow is exactly black), at equirect pixel centres (upper hemisphere, uniform in solid angle, every
10th on the horizon row, every 10th within 15° of the sun), so the texture's own interpolation is
not mixed in; **ΔE00** = CIEDE2000 of the display image: radiance × a fixed exposure (the one that
puts the reference's mean luminance at 0.18), Reinhard's x/(1+x) per channel, linear Rec.709 →
XYZ → Lab (D65).  The reference marches each direction directly (no 2D table), with 96 wavelengths,
256 view steps and the sun's optical depth integrated directly with 128 steps (no LUT).  Bake
times are whole `bake_equirect` calls with the sun LUT rebuilt (cold), the slowest situation; NumPy
times at the sunset.  "Worst situation" errors are the maximum over the three.

Times were taken while other engineers' jobs shared the two cores: each sky setting is the best of
two bakes per situation, but neighbouring rows can still swap by ~20 %.  Adding a Cycles section:
`bench/tradeoffs_cycles.py` defining `cycles_section(args, context) -> Section` (the
`Section`/`Table` of bench/tradeoffs_report.py) is picked up automatically; `context` holds the atmosphere, the situations and
the sky and cloud results.

The Cycles side (render settings against a converged render of the default scene) is measured by
`bench/tradeoffs_cycles.py`; when it runs standalone its report is docs/TRADEOFFS_CYCLES.md.

How the kernels use these numbers: `kernels.scene_needs.choose_sky_quality(tolerance)` picks the
cheapest row of the error model (written by `--write-model` to
kernels/data/measured_sky_errors.toml) whose worst-situation error is within the tolerance.
"""


def only_multiple_scattering(args):
    """Re-measure the multiple-scattering section alone (the other sections' code did not change)."""
    WRITE_IMAGES["enabled"] = not args.no_doc
    model, situations = scene_situations()
    context = {"atmosphere": model, "situations": situations, "results": {}}
    section = ms_section(args, context)
    for table in section.tables:
        print_table(table)
    if args.write_model:
        path = quality_model.MEASURED_SKY_ERRORS_PATH
        data = quality_model._load_table(path)
        meta = dict(data.get("meta", {}))
        meta["multiple_scattering_reference"] = MULTIPLE_SCATTERING_REFERENCE
        meta["multiple_scattering_quick"] = bool(args.quick)
        print("wrote", quality_model.write_measured_sky_errors(
            quality_model.load_measured_sky_errors(path), meta, path,
            multiple_scattering_rows=section.results["model_rows"]))
    if not args.no_doc:
        text = open(DOC_PATH, encoding="utf-8").read()
        block = markdown([section], "").lstrip("\n")
        start = text.find(f"\n## {section.name}\n")
        if start >= 0:
            end = text.find("\n## ", start + 1)
            text = text[:start + 1] + block + (text[end + 1:] if end >= 0 else "")
        else:
            anchor = text.find("\n## Clouds\n")
            text = text[:anchor + 1] + block + text[anchor + 1:] if anchor >= 0 else text + "\n" + block
        common.write_text_atomic(DOC_PATH, text)
        print("wrote", DOC_PATH)


MULTIPLE_SCATTERING_REFERENCE = ("accurate tables 20x96x37x33, 12 Gauss nodes a side, 24 steps a piece, 12 orders + tail, "
                                 "gather 192+32 x 64 rays x 48 steps; rows: the same bake (32 wavelengths, 32 steps, "
                                 "fine table) with each method")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer settings and samples (~30 s)")
    parser.add_argument("--write-model", action="store_true",
                        help="write kernels/data/measured_sky_errors.toml from this run")
    parser.add_argument("--no-doc", action="store_true", help="do not rewrite docs/TRADEOFFS.md")
    parser.add_argument("--doc", action="store_true", help="rewrite docs/TRADEOFFS.md even with --quick")
    parser.add_argument("--no-cycles", action="store_true", help="skip bench/tradeoffs_cycles.py")
    parser.add_argument("--only", choices=("multiple-scattering",),
                        help="run only this section: its rows replace theirs in the measured table "
                             "(with --write-model) and its section replaces its own in docs/TRADEOFFS.md")
    args = parser.parse_args(argv)
    if args.only:
        return only_multiple_scattering(args)
    WRITE_IMAGES["enabled"] = not args.no_doc and (args.doc or not args.quick)
    started = time.perf_counter()
    model, situations = scene_situations()
    context = {"atmosphere": model, "situations": situations, "results": {}}
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}, NumPy {np.__version__}")
    sections = []
    for function in SECTIONS + extra_sections(args):
        section = function(args, context)
        context["results"][section.name] = section.results
        sections.append(section)
        print(f"\n=== {section.name} ===")
        for table in section.tables:
            print_table(table)
    seconds = time.perf_counter() - started
    print(f"\ntotal {seconds:.1f} s")
    if args.write_model:
        rows = context["results"]["Sky"]["model_rows"]
        meta = {"situations": [f"{s.name} {s.sun_elevation_deg:g}/{s.sun_azimuth_deg:g} deg" for s in situations],
                "atmosphere": "skyline-sunset scene (earth-clear, aerosol x1.5, albedo 0.15)",
                "image": "512x256", "quick": bool(args.quick),
                "reference": "direct march, 96 wavelengths, 256 view steps, 128 sun steps, NumPy",
                "directions_per_situation": 200 if args.quick else 600,
                "sky": measured_sky()}
        ms_rows = context["results"]["Multiple scattering"]["model_rows"]
        meta["multiple_scattering_reference"] = MULTIPLE_SCATTERING_REFERENCE
        print("wrote", quality_model.write_measured_sky_errors(rows, meta, multiple_scattering_rows=ms_rows))
    if not args.no_doc and (args.doc or not args.quick):
        import datetime
        header = DOC_HEADER.format(
            quick=" --quick" if args.quick else "", date=datetime.date.today().isoformat(),
            machine=platform.processor() or platform.machine(), cores=os.cpu_count(),
            load=", ".join(f"{v:.1f}" for v in os.getloadavg()), seconds=seconds,
            situations=", ".join(f"{s.sun_elevation_deg:g}° ({s.name})" for s in situations)
                       + f", azimuth {situations[0].sun_azimuth_deg:g}°")
        common.write_text_atomic(DOC_PATH, markdown(sections, header, findings(context)))
        print("wrote", DOC_PATH)


if __name__ == "__main__":
    main()
