"""Our skies side by side with Blender 5.0's own Sky Texture, both rendered by Cycles, by elevation band.

Usage (from the repository root)::

    .venv/bin/python bench/vs_blender.py                 # every section, print the tables
    .venv/bin/python bench/vs_blender.py --doc           # also rewrite docs/VS_BLENDER.md and its images
    .venv/bin/python bench/vs_blender.py --single-scattering --quick
    .venv/bin/python bench/vs_blender.py --multiple-scattering --paths 12000 --doc

On 2 shared cores (load ~15): Preetham 5 s, Single Scattering ~6 minutes (the independent
converged integration of every pixel dominates), Multiple Scattering ~4 minutes with 3000
Monte Carlo paths, ~10 minutes (276 CPU s, load ~9) with 12 000.

Both skies reach the comparison through Cycles: Blender's Sky Texture and our equirect
bake (in an Environment Texture) are rendered through the same upper-hemisphere
equirectangular panorama (tests/blender_sky.py) at 1 sample with a point-sampling filter,
so pixel (i, j) of both images looks along the same direction.  Per elevation band the
tables give the ratio of the solid-angle weighted mean luminances (Y of the BT.709 RGB)
and, for colour, the largest |Δx|, |Δy| of the pixels' CIE xy.

**Single Scattering** (SINGLE_SCATTERING, densities 1, altitude 1 m) against the
``blender-single-scattering`` preset (the same published model and parameters).  Where
the two differ, tests/blender_numerics.py (a model of Blender's numerics, which
reproduces its render to 1e-4) attributes the difference to each of Blender's numerical
choices, and its converged configuration (an independent converged integration of the same
model) says which sky is right.

**Multiple Scattering** (MULTIPLE_SCATTERING, Blender 5.0's default: a 4-wavelength fit
with ground albedo 0.3) against our *accurate* multiple scattering on the
``blender-multiple-scattering`` preset (Blender's atmosphere in our format) with the same
ground albedo, no fitting to Blender; where they differ, the Monte Carlo reference of
tests/reference (at the panorama pixels nearest each band's centre, toward and away from
the sun) says which one is right.  Without ``multiple_scattering`` in kernels.sky (older
checkouts) the section reports Blender's Multiple against its own Single Scattering and
against our single scattering only, and says so.

**Preetham** (PREETHAM): the same closed form on both sides, compared per pixel.
"""
import argparse
import inspect
import io
import math
import os
import platform
import sys
import tempfile
import time

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO not in sys.path:  # a script in bench/, run as `python bench/vs_blender.py` (not the add-on)
    sys.path.insert(0, REPO)
sys.path.insert(1, os.path.join(REPO, "tests"))  # the side-by-side harness and Blender's numerics, shared

import conftest  # noqa: E402,F401  (isolates Blender's user folder before bpy is imported)
import blender_numerics  # noqa: E402
from blender_sky import BANDS_DEG, band_statistics, rec709_xyz, render_blender_sky, render_environment  # noqa: E402
from kernels import atmosphere, colour_space, common, sky  # noqa: E402

DOC_PATH = os.path.join(REPO, "docs", "VS_BLENDER.md")
IMAGE_DIR = os.path.join(REPO, "docs", "images", "vs_blender")
SS_SUNS_DEG = (0.0, 3.0, 10.0, 30.0, 60.0, 90.0)
MS_SUNS_DEG = (0.0, 5.0, 15.0, 30.0, 60.0)
SUN_ROTATION_DEG = 0.0
ALTITUDE_M = 1.0          # Blender clamps its altitude to >= 1 m
BAKE_SIZE = (1024, 512)   # our bake, rendered through Cycles' Environment Texture


def machine_line():
    load = ", ".join(f"{v:.2f}" for v in os.getloadavg())
    return f"{platform.node()} ({os.cpu_count()} CPUs, {platform.machine()}), load average {load}"


def _sun_frame(directions, sun):
    phi = math.atan2(sun[1], sun[0])
    c, s = math.cos(-phi), math.sin(-phi)
    d = directions.reshape(-1, 3)
    return np.stack([c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1], d[:, 2]], axis=-1)


def render_our_bake(model, sun, width, rows, **bake_options):
    bake = sky.bake_equirect(model, sun, *BAKE_SIZE, altitude_m=ALTITUDE_M, **bake_options)
    with tempfile.TemporaryDirectory(prefix="skyaddon-vs-blender-") as folder:
        path = sky.write_exr(os.path.join(folder, "ours.exr"), bake.image)
        pixels, directions = render_environment(path, width, rows)
    return pixels, directions, bake.seconds


def xy_difference_by_band(xyz_a, xyz_b, directions, bands=BANDS_DEG):
    xy = lambda xyz: xyz[..., :2] / np.maximum(xyz.sum(axis=-1, keepdims=True), 1e-300)
    difference = np.abs(xy(xyz_a) - xy(xyz_b))
    elevation = np.degrees(np.arcsin(np.clip(directions[..., 2], -1.0, 1.0)))
    out = {}
    for low, high in bands:
        inside = (elevation >= low) & (elevation < high)
        if np.any(inside):
            out[(low, high)] = difference[inside].max(axis=0)
    return out


def _band_means(a, b, directions):
    return {(low, high): mean for low, high, mean, *_ in band_statistics(a, b, directions)}


# ---- Preetham -------------------------------------------------------------------------

PREETHAM_CASES = ((3.0, 30.0), (2.0, 10.0), (6.0, 60.0), (9.0, 5.0))   # (turbidity, sun elevation °)
BLENDER_PREETHAM_SCALE = 0.06 * 683.0 / 1000.0   # Blender 0.06·kcd·m⁻² against our cd·m⁻²/683


def preetham(width, rows):
    from kernels.preetham import Preetham

    results = []
    for turbidity, elevation in PREETHAM_CASES:
        sun = sky.sun_direction(elevation, 40.0)
        pixels, directions = render_blender_sky("PREETHAM", width, rows, sun_direction=sun, turbidity=turbidity)
        ours = Preetham(turbidity).sky_xyz(directions.reshape(-1, 3), sun).reshape(pixels.shape)
        theirs = rec709_xyz(pixels)
        results.append({"case": (turbidity, elevation),
                        "xy": xy_difference_by_band(theirs, ours, directions),
                        "luminance": {(low, high): (smallest, largest) for low, high, _, smallest, largest, _ in
                                      band_statistics(theirs[..., 1] / BLENDER_PREETHAM_SCALE, ours[..., 1],
                                                      directions)}})
    return results


def preetham_table(results):
    header = "| band | " + " | ".join(f"T {t:g}, sun {e:g}°" for t, e in (r["case"] for r in results)) + " |"
    lines = ["**Largest |Δx|, |Δy| per band** (Blender's PREETHAM against ours; luminance ratio, "
             "divided by 0.06·683/1000, within [min, max])", "", header, "| --- |" + " ---: |" * len(results)]
    for band in BANDS_DEG:
        cells = []
        for r in results:
            if band in r["xy"]:
                low, high = r["luminance"].get(band, (float("nan"), float("nan")))
                cells.append("{:.1e}, {:.1e} [{:.5f}, {:.5f}]".format(*r["xy"][band], low, high))
            else:
                cells.append("–")
        lines.append(f"| {_band_label(band)} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


# ---- Single Scattering ------------------------------------------------------------------

def single_scattering(width, rows, suns):
    preset = atmosphere.load_preset("blender-single-scattering")
    results = []
    for elevation in suns:
        started = time.perf_counter()
        sun = sky.sun_direction(elevation, SUN_ROTATION_DEG)
        blender_rgb, directions = render_blender_sky(
            "SINGLE_SCATTERING", width, rows, sun_elevation_deg=elevation, sun_rotation_deg=SUN_ROTATION_DEG,
            altitude=ALTITUDE_M, air_density=1.0, aerosol_density=1.0, ozone_density=1.0)
        ours_rgb, _, _ = render_our_bake(preset, sun, width, rows)
        blender, ours = rec709_xyz(blender_rgb), rec709_xyz(ours_rgb)
        views = _sun_frame(directions, sun)
        e = math.radians(elevation)
        luminance = lambda **choices: blender_numerics.xyz(
            blender_numerics.spectra(views, e, ALTITUDE_M, **choices))[:, 1].reshape(directions.shape[:2])
        model_texture = blender_numerics.texture_xyz(views, e, ALTITUDE_M, **blender_numerics.BLENDER)
        model_texture = model_texture.reshape(blender.shape)
        # Cycles clamps negative Rec.709 components (a deep red low sky is out of gamut)
        model_clamped = rec709_xyz(np.maximum(model_texture @ colour_space.xyz_to_rgb_matrix().T, 0.0))
        model_direct = luminance(**blender_numerics.BLENDER)
        midpoint = luminance(view_steps=32, attenuation="midpoint", sun="gauss_laguerre")
        fine_steps = luminance(view_steps=blender_numerics.CONVERGED["view_steps"], attenuation="midpoint",
                               sun="gauss_laguerre")
        converged = luminance(**blender_numerics.CONVERGED)
        y = lambda xyz: xyz[..., 1]
        results.append({
            "sun": elevation,
            "blender/ours": _band_means(y(blender), y(ours), directions),
            "ours/converged": _band_means(y(ours), converged, directions),
            "blender/converged": _band_means(y(blender), converged, directions),
            "blender/model": _band_means(y(blender), y(model_clamped), directions),
            "far-end attenuation": _band_means(model_direct, midpoint, directions),
            "32 equal steps": _band_means(midpoint, fine_steps, directions),
            "texture": _band_means(y(model_texture), model_direct, directions),
            "sun depth (Gauss-Laguerre)": _band_means(fine_steps, converged, directions),
            "xy": xy_difference_by_band(blender, ours, directions),
            "images": (blender_rgb, ours_rgb),
            "seconds": time.perf_counter() - started,
        })
        print(f"single scattering, sun {elevation:g}°: {results[-1]['seconds']:.1f} s", flush=True)
    return results


def _band_label(band):
    return f"{band[0]:g}–{band[1]:g}°"


def single_scattering_tables(results):
    lines = []
    bands = list(results[0]["blender/ours"])
    header = "| band | " + " | ".join(f"sun {r['sun']:g}°" for r in results) + " |"
    rule = "| --- |" + " ---: |" * len(results)
    for key, title in (("blender/ours", "Blender / ours (luminance, both rendered by Cycles)"),
                       ("ours/converged", "Ours / independent converged integration"),
                       ("blender/converged", "Blender / independent converged integration"),
                       ("blender/model", "Blender / model of Blender's numerics, gamut clamp included "
                                         "(reproduction check)")):
        lines += [f"**{title}**", "", header, rule]
        for band in bands:
            lines.append(f"| {_band_label(band)} | " + " | ".join(f"{r[key].get(band, float('nan')):.3f}"
                                                                  for r in results) + " |")
        lines.append("")
    lines += ["**Blender's deficit by cause** (factor each numerical choice applies, Blender's over the "
              "converged one; their product is Blender / converged)", ""]
    causes = ("far-end attenuation", "32 equal steps", "texture", "sun depth (Gauss-Laguerre)")
    lines += ["| band | " + " | ".join(f"sun {r['sun']:g}°" for r in results) + " |", rule]
    for band in bands:
        cells = []
        for r in results:
            cells.append(" · ".join(f"{r[c].get(band, float('nan')):.3f}" for c in causes))
        lines.append(f"| {_band_label(band)} | " + " | ".join(cells) + " |")
    lines += ["", "(each cell: " + " · ".join(causes) + ")", "",
              "**Chromaticity**: largest |Δx|, |Δy| between Blender's pixels and ours", "", header, rule]
    for band in bands:
        lines.append(f"| {_band_label(band)} | " + " | ".join(
            "{:.4f}, {:.4f}".format(*r["xy"][band]) if band in r["xy"] else "–" for r in results) + " |")
    lines.append("")
    return "\n".join(lines)


# ---- Multiple Scattering ---------------------------------------------------------------

def multiple_scattering_available():
    return "multiple_scattering" in inspect.signature(sky.bake_equirect).parameters


def monte_carlo_module():
    """tests/reference/monte_carlo.py (the independent reference), or None before it exists."""
    try:
        from reference import monte_carlo
    except ImportError:
        return None
    return monte_carlo


def band_centre_pixels(directions, sun):
    """Flat indices of panorama pixels: per band, the row nearest its centre elevation, in the
    columns nearest the sun's azimuth and the opposite one (B·2,)."""
    rows, width = directions.shape[:2]
    elevation = np.degrees(np.arcsin(directions[:, 0, 2]))
    azimuth = np.arctan2(directions[0, :, 1], directions[0, :, 0])
    sun_azimuth = math.atan2(sun[1], sun[0])
    columns = [int(np.argmin(np.abs(np.angle(np.exp(1j * (azimuth - target))))))
               for target in (sun_azimuth, sun_azimuth + math.pi)]
    picked = []
    for low, high in BANDS_DEG:
        row = int(np.argmin(np.abs(elevation - 0.5 * (low + high))))
        picked += [row * width + column for column in columns]
    return np.array(picked)


def reference_by_band(preset, sun, blender_rgb, directions, paths):
    """Per band: (ours accurate / MC, Blender / MC, MC relative standard error).

    At two panorama pixels per band (:func:`band_centre_pixels`), so Blender's value is its
    render's pixel; ours is spectral_radiance with multiple_scattering="accurate" (no table,
    no texture); the Monte Carlo reference is tests/reference/monte_carlo.py on the same
    atmosphere and wavelengths (luminance Y of 16 wavelengths, 380–780 nm).
    """
    monte_carlo = monte_carlo_module()
    picked = band_centre_pixels(directions, sun)
    views = directions.reshape(-1, 3)[picked]
    wavelengths = np.linspace(380.0, 780.0, 16)
    weights = colour_space.cmf_weights(wavelengths)[1]
    ours = sky.spectral_radiance(preset, wavelengths, views, sun, ALTITUDE_M, multiple_scattering="accurate") @ weights
    result = monte_carlo.radiance_in_batches(preset, wavelengths, views, sun, ALTITUDE_M, batch=min(paths, 3000),
                                             max_paths=paths, seed=1)
    reference = result.radiance @ weights
    error = np.sqrt((result.standard_error ** 2) @ (weights ** 2)) / reference
    blender = rec709_xyz(blender_rgb).reshape(-1, 3)[picked, 1]
    rows = {}
    for index, band in enumerate(BANDS_DEG):
        part = slice(2 * index, 2 * index + 2)
        rows[band] = (float(np.mean(ours[part] / reference[part])), float(np.mean(blender[part] / reference[part])),
                      float(np.max(error[part])))
    return rows


def multiple_scattering(width, rows, suns, paths=3000):
    ss_preset = atmosphere.load_preset("blender-single-scattering")
    ms_preset = atmosphere.load_preset("blender-multiple-scattering")
    available = multiple_scattering_available()
    results = []
    for elevation in suns:
        started = time.perf_counter()
        sun = sky.sun_direction(elevation, SUN_ROTATION_DEG)
        common = dict(sun_elevation_deg=elevation, sun_rotation_deg=SUN_ROTATION_DEG, altitude=ALTITUDE_M,
                      air_density=1.0, aerosol_density=1.0, ozone_density=1.0)
        ms_rgb, directions = render_blender_sky("MULTIPLE_SCATTERING", width, rows, **common)
        ss_rgb, _ = render_blender_sky("SINGLE_SCATTERING", width, rows, **common)
        ours_ss_rgb, _, _ = render_our_bake(ss_preset, sun, width, rows)
        y = lambda rgb: rec709_xyz(rgb)[..., 1]
        row = {"sun": elevation, "blender ms/blender ss": _band_means(y(ms_rgb), y(ss_rgb), directions),
               "blender ms/our ss": _band_means(y(ms_rgb), y(ours_ss_rgb), directions),
               "images": (ms_rgb, ours_ss_rgb)}
        if available:
            ours_ms_rgb, _, seconds = render_our_bake(ms_preset, sun, width, rows, multiple_scattering="accurate")
            row["blender ms/our ms"] = _band_means(y(ms_rgb), y(ours_ms_rgb), directions)
            row["xy"] = xy_difference_by_band(rec709_xyz(ms_rgb), rec709_xyz(ours_ms_rgb), directions)
            row["images"] = (ms_rgb, ours_ms_rgb)
            row["bake seconds"] = seconds
            if monte_carlo_module() is not None:
                row["reference"] = reference_by_band(ms_preset, sun, ms_rgb, directions, paths)
        row["seconds"] = time.perf_counter() - started
        results.append(row)
        print(f"multiple scattering, sun {elevation:g}°: {row['seconds']:.1f} s", flush=True)
    return results


def multiple_scattering_tables(results):
    lines = []
    bands = list(results[0]["blender ms/blender ss"])
    header = "| band | " + " | ".join(f"sun {r['sun']:g}°" for r in results) + " |"
    rule = "| --- |" + " ---: |" * len(results)
    keys = [("blender ms/blender ss", "Blender Multiple / Blender Single Scattering"),
            ("blender ms/our ss", "Blender Multiple Scattering / our single scattering (blender-single-scattering)")]
    if "blender ms/our ms" in results[0]:
        keys.append(("blender ms/our ms", "Blender Multiple Scattering / our accurate multiple scattering "
                                          "(blender-multiple-scattering, ground albedo 0.3)"))
    for key, title in keys:
        lines += [f"**{title}**", "", header, rule]
        for band in bands:
            lines.append(f"| {_band_label(band)} | " + " | ".join(f"{r[key].get(band, float('nan')):.3f}"
                                                                  for r in results) + " |")
        lines.append("")
    if "xy" in results[0]:
        lines += ["**Chromaticity**: largest |Δx|, |Δy| between Blender's Multiple Scattering and ours", "",
                  header, rule]
        for band in bands:
            lines.append(f"| {_band_label(band)} | " + " | ".join(
                "{:.4f}, {:.4f}".format(*r["xy"][band]) if band in r["xy"] else "–" for r in results) + " |")
        lines.append("")
    if "reference" in results[0]:
        lines += ["**Against the Monte Carlo reference** (tests/reference/monte_carlo.py, same atmosphere, 16 "
                  "wavelengths, the panorama pixels nearest each band's centre toward and away from the sun): ours / MC · "
                  "Blender / MC "
                  "(± the reference's largest relative standard error)", "", header, rule]
        for band in bands:
            lines.append(f"| {_band_label(band)} | " + " | ".join(
                "{:.3f} · {:.3f} (±{:.3f})".format(*r["reference"][band]) for r in results) + " |")
        lines.append("")
    if "blender ms/our ms" not in results[0]:
        lines += ["Our multiple scattering is not in kernels.sky yet: the comparison with it (and with the "
                  "Monte Carlo reference) is pending; the image compares Blender's Multiple Scattering with our "
                  "single scattering.", ""]
    return "\n".join(lines)


# ---- images and the document -----------------------------------------------------------

def write_strip(path, rows_of_images, titles):
    """A PNG: per sun one row of [Blender | ours | ratio]; display-referred (exposure per row)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(len(rows_of_images), 3, figsize=(12, 1.6 * len(rows_of_images) + 0.6),
                                squeeze=False)
    for row, ((blender, ours), title) in enumerate(zip(rows_of_images, titles)):
        weights = colour_space.luminance_weights()
        scale = 0.18 / max(float(np.median(blender @ weights)), 1e-30)
        for column, image in enumerate((blender, ours)):
            display = np.clip(image * scale, 0.0, 1.0) ** (1 / 2.2)
            axes[row, column].imshow(display, aspect="auto", interpolation="nearest")
        ratio = (blender @ weights) / np.maximum(ours @ weights, 1e-30)
        shown = axes[row, 2].imshow(ratio, aspect="auto", cmap="RdBu", vmin=0.7, vmax=1.3, interpolation="nearest")
        axes[row, 0].set_ylabel(title, fontsize=8)
        for column in range(3):
            axes[row, column].set_xticks([])
            axes[row, column].set_yticks([])
    axes[0, 0].set_title("Blender (Cycles)", fontsize=9)
    axes[0, 1].set_title("ours (Cycles, our bake)", fontsize=9)
    axes[0, 2].set_title("luminance Blender / ours", fontsize=9)
    figure.colorbar(shown, ax=axes[:, 2], fraction=0.05)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=90)
    plt.close(figure)
    common.write_bytes_atomic(path, buffer.getvalue())


def _section(name, body):
    return f"<!-- section:{name} -->\n{body.rstrip()}\n<!-- end:{name} -->\n"


def update_doc(sections, header):
    """Rewrite docs/VS_BLENDER.md: the sections measured now replace theirs, others are kept."""
    old = open(DOC_PATH).read() if os.path.exists(DOC_PATH) else ""
    kept = {}
    for name in SECTIONS:
        start, end = f"<!-- section:{name} -->", f"<!-- end:{name} -->"
        if start in old and end in old:
            kept[name] = old[old.index(start):old.index(end) + len(end)] + "\n"
    kept.update({name: _section(name, body) for name, body in sections.items()})
    text = header + "\n" + "\n".join(kept[name] for name in SECTIONS if name in kept)
    common.write_text_atomic(DOC_PATH, text)


SECTIONS = ("preetham", "single-scattering", "multiple-scattering")
DOC_HEADER = """# Side by side with Blender 5.0's Sky Texture

Generated by `bench/vs_blender.py --doc` (the method is in its docstring): Blender's Sky
Texture and our bake, both rendered by Cycles through the same upper-hemisphere panorama,
compared per elevation band. Ratios are of solid-angle weighted mean luminances.
"""

PREETHAM_FINDINGS = """## Preetham

The same closed form (Preetham, Shirley & Smits 1999, Appendix A.2, with the Perez 1993
distribution) on both sides, so the skies must agree to rounding: chromaticity per pixel,
and luminance up to the two unit conventions (Blender 0.06 × kcd·m⁻², ours cd·m⁻²/683).
Before the colour fix (XYZ was white-balanced from E to D65 before conversion) our zenith at
turbidity 3, sun 30° read x = 0.2293, y = 0.2451 against the paper's and Blender's 0.2449,
0.2526; the largest |Δx|, |Δy| per band was 0.016–0.022 and that of the rgb
chromaticity 0.054–0.064, in every band (same four skies). Now:

"""

MS_FINDINGS = """## Multiple Scattering

Blender 5.0's default sky (MULTIPLE_SCATTERING: single scattering at 630/560/490/430 nm plus
an analytic multiple-scattering fit for Earth, a fitted spectral → XYZ matrix, ground albedo
0.3) against our *accurate* multiple scattering on the same atmosphere: the
`blender-multiple-scattering` preset holds Blender's profiles, coefficients and ground albedo
in our format (with our ASTM sun and 233 K ozone cross-sections, since Blender defines only
four point samples). Nothing is fitted to Blender. The Monte Carlo reference
(tests/reference/monte_carlo.py, independent, spectral) on the same atmosphere arbitrates:

- **Blender's sky is darker than ours, most in the low sky**: 10–12 % at 0–2° elevation,
  6–10 % at 2–5°, 2–10 % from 5° to 40°, 0.5–6 % above 60° (least above 60° for suns from 15°
  up); the 5° sun is 6–10 % darker in every band.
- **The reference supports ours wherever the two differ**: ours / MC is 0.976–1.013 in every
  band for every sun (the reference's standard error 0.2–1.9 %, 12 000 paths per direction),
  while Blender / MC is 0.86–0.90 at 0–2°, 0.92–0.97 at 2–5° and 0.92–1.01 above. For this
  atmosphere Blender's low sky is 10–14 % too dark, and for a 5° sun its sky above 2° is 5–8 %
  too dark.
- **With the sun on the horizon** ours / MC is now 0.976–1.011 in every band (0.993 ± 1.3 % at
  0–2°), where before the low-sun fix of the tables' sun coordinate (docs/NUMERICS.md) it was
  1.11 at 0–2° and 1.03–1.06 from 20° to 50°. Blender / MC is 0.86 at 0–2° and 0.96–0.99 above
  2°: within 1–4 % of the reference above 2° (ours within 0–3 %), ours as close or closer in every band.
  With today's tables (48 sun offsets instead of 28, the gather on (32 + 6) × 17 rays) ours /
  MC moved by ≤ 0.005, toward 1 in the low sky of the 0° and 5° suns (0.988 → 0.993 at 0–2°).
- Colour: the two differ by up to 0.052 in x and 0.059 in y at the horizon with the sun at
  0°, 0.01–0.024 in the low sky otherwise and ≤ 0.011 in the 80–90° band.
- What the reference cannot separate: Blender's value comes from its 4-wavelength spectral
  fit, its point-sampled sun (19 % below the ASTM table at 430 nm, a Fraunhofer line), its
  own ozone cross-sections and its fitted multiple-scattering term; the reference says which
  sky is right for this atmosphere, not which of Blender's approximations costs what.

"""

SS_FINDINGS = """## Single Scattering

Same model, same published parameters (the `blender-single-scattering` preset); the
differences are Blender's numerics, and each is accounted for: the model of Blender's
numerics reproduces its render to the last table, and its converged configuration (an
independent integration, nothing shared with kernels.sky) agrees with ours to a few
tenths of a per cent in every band. Blender's sky is the one that is off:

- **0–10° elevation (every sun): its 32 equal view steps, each attenuated by the optical
  depth to the step's far end.** The chord to the top is 300–880 km long near the
  horizon, so a step is 10–27 km, with an optical depth of 0.5–0.9 near the ground at
  550 nm; attenuating the whole step as if it were at its far end removes e^(−τ/2) of
  its light. With 32 steps the far-end attenuation alone makes the 0–2° band 14–25 % too
  dark and the 2–5° band 6–14 % (least for a sun on the horizon, whose low sky is lit
  mostly far away).
- **Around a high sun: the same 32 equal steps against the 1.2 km aerosol layer, and the
  texture.** Looking up, a step is 1.9 km, longer than the aerosol scale height, so the
  midpoint density misses 3–7 % of the aerosol's forward-scattered light (most for a sun
  at the zenith); the 512×256 texture (bilinear, with a half-texel offset in elevation)
  blurs the forward peak by another 2–4 % (and darkens the 0–2° band by 2–5 %).
- The 8-node Gauss–Laguerre sun optical depth costs ≤ 0.5 % for suns from 3° up, but 2–4 %
  with the sun on the horizon (grazing sun rays); the 21-wavelength colour sum 0.1 %.
- Colour follows, since the far-end factor e^(−τ/2) depends on the wavelength: Blender's
  0–5° sky is up to 0.03 off in x and y; above 20° the two agree within 0.004.

"""


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--preetham", action="store_true")
    parser.add_argument("--single-scattering", action="store_true")
    parser.add_argument("--multiple-scattering", action="store_true")
    parser.add_argument("--quick", action="store_true", help="coarser panorama, fewer suns")
    parser.add_argument("--paths", type=int, default=3000,
                        help="Monte Carlo paths per direction for the multiple-scattering reference (default 3000)")
    parser.add_argument("--doc", action="store_true", help="rewrite docs/VS_BLENDER.md and its images")
    args = parser.parse_args(argv)
    both = not (args.preetham or args.single_scattering or args.multiple_scattering)
    width, rows = (12, 45) if args.quick else (24, 90)
    started = time.perf_counter()
    print(machine_line())
    sections = {}
    if both or args.preetham:
        table = preetham_table(preetham(width, rows))
        print(table)
        sections["preetham"] = PREETHAM_FINDINGS + f"Measured on {machine_line()}; panorama {width}×{rows}.\n\n" + table
    if both or args.single_scattering:
        suns = SS_SUNS_DEG[1::2] if args.quick else SS_SUNS_DEG
        results = single_scattering(width, rows, suns)
        tables = single_scattering_tables(results)
        print(tables)
        image = os.path.join(IMAGE_DIR, "single_scattering.png")
        body = (SS_FINDINGS + f"Measured on {machine_line()}; panorama {width}×{rows} (1° rows), our bake "
                f"{BAKE_SIZE[0]}×{BAKE_SIZE[1]} at the default quality.\n\n" + tables
                + "\n![Blender, ours and their ratio per sun](images/vs_blender/single_scattering.png)\n")
        sections["single-scattering"] = body
        if args.doc:
            write_strip(image, [r["images"] for r in results], [f"sun {r['sun']:g}°" for r in results])
    if both or args.multiple_scattering:
        suns = MS_SUNS_DEG[::2] if args.quick else MS_SUNS_DEG
        results = multiple_scattering(width, rows, suns, paths=args.paths)
        tables = multiple_scattering_tables(results)
        print(tables)
        findings = MS_FINDINGS if multiple_scattering_available() else "## Multiple Scattering\n\n"
        body = (findings + f"Measured on {machine_line()}; panorama {width}×{rows}, our bake {BAKE_SIZE[0]}×"
                f"{BAKE_SIZE[1]}, {args.paths} Monte Carlo paths per direction.\n\n" + tables
                + "\n![Blender's Multiple Scattering, ours and their ratio per sun]"
                  "(images/vs_blender/multiple_scattering.png)\n")
        sections["multiple-scattering"] = body
        if args.doc:
            write_strip(os.path.join(IMAGE_DIR, "multiple_scattering.png"), [r["images"] for r in results],
                        [f"sun {r['sun']:g}°" for r in results])
    if args.doc:
        update_doc(sections, DOC_HEADER)
        print(f"wrote {DOC_PATH}")
    print(f"total {time.perf_counter() - started:.0f} s")


if __name__ == "__main__":
    main()
