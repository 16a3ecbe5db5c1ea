"""The accurate multiple scattering against the Monte Carlo reference (tests/reference), case by case.

For observers at 0, 1 and 10 km, ground albedo 0.1 and 0.3 (each pair at least once) and suns
from the zenith to the horizon (plus a −4° twilight), at 8 directions each (the zenith, the
horizon toward, across and away from the sun, 5° and 30° elevation toward and away from it)
and 3 wavelengths: the ratio of the default accurate sky, of the converged accurate solution
(bench/sky_ms.py's CONVERGED) and of Hillaire's fast method to the reference, with the
reference's own noise σ (its standard error over independent paths).

The reference runs in batches of ``--batch`` paths per direction and wavelength (independent
seeds) until the median σ/L of a case's 24 direction-wavelength pairs is at most
``--target-noise`` or ``--max-paths`` is reached; batches combine as the mean of their means
with σ = √(Σ σ_b²)/B.  Per case the table gives the mean ratio (its noise ≈ √(Σσ²)/24 is the
"noise of the mean") and the worst pair's ratio with its own σ and its distance from 1 in σ.
A pair disagrees beyond noise when |ratio − 1| > 4σ (with 216 pairs in all, pure noise
reaches about 3.5σ) and a case when |mean − 1| > 3 × the noise of the mean; disagreements
are listed under the table.  Prints Markdown, writes bench/out/sky_ms_mc.json (the
reference's radiance and σ included).

``--reuse-reference`` reads that file instead of running the reference and the converged
solution again, and recomputes only the default, fast and off rows (after a change of the
default tables).

    nice -n 5 .venv/bin/python bench/sky_ms_mc.py --batch 20000 --target-noise 0.01 --max-paths 600000
    nice -n 5 .venv/bin/python bench/sky_ms_mc.py --reuse-reference      # the default rows only, minutes

The first: 253 CPU s of reference for the 9 cases and ~100 CPU s for each albedo's converged
tables (cached on disk in bench/out/ms_tables), ~25 minutes wall on 2 cores shared at load 4–9.
"""
import argparse
import json
import os
import resource
import sys
import time

import numpy as np

BENCH = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(BENCH)
if REPO not in sys.path:  # a script in bench/, run as `python bench/sky_ms_mc.py`
    sys.path.insert(0, REPO)

from kernels import atmosphere, sky  # noqa: E402
from tests.reference import monte_carlo  # noqa: E402

sys.path.insert(0, BENCH)
from sky_ms import CONVERGED  # noqa: E402

OUT_PATH = os.path.join(BENCH, "out", "sky_ms_mc.json")
# The tables on disk by content hash (kernels.sky.ms_cache): the memory cache holds 4 entries, fewer
# than the 2 albedos × 4 settings, so without it the converged tables (~100 CPU s each) were recomputed
# for every case.
TABLE_CACHE = os.path.join(BENCH, "out", "ms_tables")
WAVELENGTHS = np.array([450.0, 550.0, 650.0])
VIEWS = [(90, 0), (1, 0), (1, 90), (1, 180), (5, 0), (5, 180), (30, 0), (30, 180)]   # (elevation, azimuth) °
CASES = [  # (albedo, sun elevation °, observer altitude m)
    (0.1, 90.0, 0.0), (0.3, 60.0, 0.0), (0.1, 30.0, 1000.0), (0.3, 15.0, 10000.0), (0.1, 5.0, 0.0),
    (0.3, 2.0, 1000.0), (0.3, 0.0, 0.0), (0.1, 0.0, 10000.0), (0.3, -4.0, 0.0)]
PAIR_SIGMAS = 4.0     # a pair beyond noise
MEAN_SIGMAS = 3.0     # a case's mean beyond noise
MODELS = ("default", "converged", "fast", "off")


def cpu_seconds():
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def reference(model, views, sun, altitude, seed, batch, target, max_paths):
    """(radiance, σ, paths) of the Monte Carlo reference in independent batches (see the module docstring)."""
    result = monte_carlo.radiance_in_batches(model, WAVELENGTHS, views, sun, altitude, batch=batch, max_paths=max_paths,
                                             target_noise=target, seed=seed)
    return result.radiance, result.standard_error, result.paths


def model_values(model, views, sun, altitude, names):
    settings = {"default": "accurate", "converged": CONVERGED, "fast": "fast", "off": "off"}
    return {name: sky.spectral_radiance(model, WAVELENGTHS, views, sun, altitude,
                                        multiple_scattering=settings[name], time_limit_s=float("inf"),
                                        cache_dir=TABLE_CACHE)
            for name in names}


def summarise(row, values, mc, sigma):
    rel_sigma = sigma / mc
    row["noise_of_mean"] = float(np.sqrt((rel_sigma ** 2).sum()) / rel_sigma.size)
    row["sigma_median"] = float(np.median(rel_sigma))
    row["sigma_max"] = float(rel_sigma.max())
    for name, value in values.items():
        ratio = value / mc
        worst = int(np.argmax(np.abs(ratio - 1.0)))
        z = np.abs(ratio - 1.0) / rel_sigma
        row[f"{name}_mean"] = float(ratio.mean())
        row[f"{name}_worst"] = float(ratio.flat[worst])
        row[f"{name}_worst_sigma"] = float(rel_sigma.flat[worst])
        row[f"{name}_max_z"] = float(z.max())
        row[f"{name}_ratios"] = ratio.tolist()
        row[f"{name}_radiance"] = value.tolist()
    return row


def disagreements(row):
    """Where default or converged is off the reference beyond its noise (see the module docstring)."""
    found = []
    ratios_shape = (len(VIEWS), WAVELENGTHS.size)
    rel_sigma = np.array(row["sigma"]).reshape(ratios_shape)
    for name in ("default", "converged"):
        ratio = np.array(row[f"{name}_ratios"]).reshape(ratios_shape)
        if abs(row[f"{name}_mean"] - 1.0) > MEAN_SIGMAS * row["noise_of_mean"]:
            found.append(f"{name} mean {row[f'{name}_mean']:.4f} (noise {row['noise_of_mean']:.4f})")
        for (v, w) in zip(*np.nonzero(np.abs(ratio - 1.0) > PAIR_SIGMAS * rel_sigma)):
            elevation, azimuth = VIEWS[v]
            found.append(f"{name} at elevation {elevation}°, azimuth {azimuth}° from the sun, "
                         f"{WAVELENGTHS[w]:g} nm: {ratio[v, w]:.4f} (σ {rel_sigma[v, w]:.4f})")
    return found


def print_table(rows):
    print("| albedo | observer | sun | paths | σ median / max | noise of the mean | default/MC mean | worst (σ) | "
          "converged/MC mean | worst (σ) | fast/MC mean | worst |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for row in rows:
        cells = [f"{row['albedo']}", f"{row['altitude_m'] / 1000:g} km", f"{row['sun_elevation_deg']:g}°",
                 f"{row['paths']}", f"{100 * row['sigma_median']:.1f} / {100 * row['sigma_max']:.1f} %",
                 f"{100 * row['noise_of_mean']:.2f} %"]
        for name in ("default", "converged"):
            cells += [f"{row[f'{name}_mean']:.4f}", f"{row[f'{name}_worst']:.3f} ({100 * row[f'{name}_worst_sigma']:.1f} %)"]
        cells += [f"{row['fast_mean']:.3f}", f"{row['fast_worst']:.3f}"]
        print("| " + " | ".join(cells) + " |")
    found = [(row, d) for row in rows for d in disagreements(row)]
    print(f"\nbeyond noise (pair > {PAIR_SIGMAS:g}σ, mean > {MEAN_SIGMAS:g}× its noise): "
          + ("none" if not found else ""))
    for row, text in found:
        print(f"* albedo {row['albedo']}, {row['altitude_m'] / 1000:g} km, sun {row['sun_elevation_deg']:g}°: {text}")


def save(args, rows):
    """Merge ``rows`` into bench/out/sky_ms_mc.json by case (after every case, so that a stopped run keeps
    what it measured, and a run of some cases keeps the others)."""
    key = lambda r: (r["albedo"], r["sun_elevation_deg"], r["altitude_m"])  # noqa: E731
    merged = {}
    if os.path.isfile(OUT_PATH):
        with open(OUT_PATH) as stream:
            merged = {key(r): r for r in json.load(stream)["rows"]}
    merged.update({key(r): r for r in rows})
    ordered = [merged[c] for c in CASES if c in merged]
    os.makedirs(os.path.dirname(OUT_PATH), exist_ok=True)
    with open(OUT_PATH + ".tmp", "w") as stream:
        json.dump({"preset": args.preset, "rows": ordered}, stream, indent=1)
    os.replace(OUT_PATH + ".tmp", OUT_PATH)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--batch", type=int, default=10000, help="MC paths per direction and wavelength per batch")
    parser.add_argument("--target-noise", type=float, default=0.01,
                        help="stop a case's reference when the median σ/L of its pairs is at most this")
    parser.add_argument("--max-paths", type=int, default=400000, help="MC paths per direction and wavelength, at most")
    parser.add_argument("--cases", default=None, help="comma-separated case indices (default: all)")
    parser.add_argument("--preset", default="earth-clear")
    parser.add_argument("--reuse-reference", action="store_true",
                        help="take the reference and the converged rows from bench/out/sky_ms_mc.json")
    args = parser.parse_args()
    if args.batch < 2 or args.max_paths < args.batch or not args.target_noise > 0:
        print("--batch: must be >= 2 and <= --max-paths, --target-noise > 0", file=sys.stderr)
        sys.exit(2)
    indices = range(len(CASES)) if args.cases is None else [int(i) for i in args.cases.split(",")]
    previous = {}
    if args.reuse_reference:
        with open(OUT_PATH) as stream:
            stored = json.load(stream)
        previous = {(r["albedo"], r["sun_elevation_deg"], r["altitude_m"]): r for r in stored["rows"]}
    print(f"load average {', '.join(f'{v:.2f}' for v in os.getloadavg())}; preset {args.preset}; "
          + ("reference reused from " + OUT_PATH if args.reuse_reference else
             f"batches of {args.batch} paths to median σ ≤ {args.target_noise:g} or {args.max_paths} paths"),
          flush=True)
    views = np.array([sky.sun_direction(e, a) for e, a in VIEWS])
    rows = []
    for index in indices:
        albedo, elevation, altitude = CASES[index]
        model = atmosphere.load_preset(args.preset).with_ground_albedo(albedo)
        sun = sky.sun_direction(elevation, 0.0)
        row = {"albedo": albedo, "sun_elevation_deg": elevation, "altitude_m": altitude}
        started = cpu_seconds()
        if args.reuse_reference:
            old = previous[(albedo, elevation, altitude)]
            mc, sigma = np.array(old["mc_radiance"]), np.array(old["mc_sigma"])
            row.update(paths=old["paths"], mc_cpu_seconds=old["mc_cpu_seconds"], reference_load=old["load"])
            values = model_values(model, views, sun, altitude, ("default", "fast", "off"))
            values["converged"] = np.array(old["converged_radiance"])
            row["converged_cpu_seconds"] = old["converged_cpu_seconds"]
        else:
            values = model_values(model, views, sun, altitude, ("converged",))
            row["converged_cpu_seconds"] = cpu_seconds() - started
            values.update(model_values(model, views, sun, altitude, ("default", "fast", "off")))
            started = cpu_seconds()
            mc, sigma, paths = reference(model, views, sun, altitude, 100 + index, args.batch, args.target_noise,
                                         args.max_paths)
            row.update(paths=paths, mc_cpu_seconds=cpu_seconds() - started)
        row.update(mc_radiance=mc.tolist(), mc_sigma=sigma.tolist(), sigma=(sigma / mc).ravel().tolist(),
                   load=list(os.getloadavg()))
        rows.append(summarise(row, values, mc, sigma))
        print(f"case {index}: albedo {albedo}, {altitude / 1000:g} km, sun {elevation:g}°: {row['paths']} paths, "
              f"MC {row['mc_cpu_seconds']:.0f} CPU s, converged tables {row['converged_cpu_seconds']:.0f} CPU s, "
              f"σ median {row['sigma_median']:.4f}, default {row['default_mean']:.4f}, "
              f"converged {row['converged_mean']:.4f}, load {row['load'][0]:.1f}", flush=True)
        save(args, rows)
    print()
    print_table(rows)


if __name__ == "__main__":
    main()
