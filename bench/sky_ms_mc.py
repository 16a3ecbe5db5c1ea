"""The accurate multiple scattering against the Monte Carlo reference (tests/reference), case by case.

For observers at 0, 1 and 10 km, ground albedo 0.1 and 0.3 and suns from the zenith to the
horizon (plus a −4° twilight), at 8 directions each (the zenith, the horizon toward, across
and away from the sun, 5° and 30° elevation toward and away from it) and 3 wavelengths:
the ratio of the default accurate sky, of the converged accurate solution (bench/sky_ms.py's
CONVERGED) and of Hillaire's fast method to the reference, with the reference's own noise.
A ratio's spread is mostly that noise; its mean over a case's 24 direction-wavelength pairs
(noise ≈ σ/√24) is the bias.  Prints a Markdown table, writes bench/out/sky_ms_mc.json.

    .venv/bin/python bench/sky_ms_mc.py --paths 8000      # 10–30 minutes on 2 shared cores
"""
import argparse
import json
import os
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

WAVELENGTHS = np.array([450.0, 550.0, 650.0])
VIEWS = [(90, 0), (1, 0), (1, 90), (1, 180), (5, 0), (5, 180), (30, 0), (30, 180)]   # (elevation, azimuth) °
CASES = [  # (albedo, sun elevation °, observer altitude m)
    (0.1, 90.0, 0.0), (0.3, 60.0, 0.0), (0.1, 30.0, 1000.0), (0.3, 15.0, 10000.0), (0.1, 5.0, 0.0),
    (0.3, 2.0, 1000.0), (0.3, 0.0, 0.0), (0.1, 0.0, 10000.0), (0.3, -4.0, 0.0)]


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--paths", type=int, default=8000, help="MC paths per direction and wavelength")
    parser.add_argument("--preset", default="earth-clear")
    args = parser.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f}; preset {args.preset}; {args.paths} paths", flush=True)
    views = np.array([sky.sun_direction(e, a) for e, a in VIEWS])
    rows = []
    print("| albedo | observer | sun | default/MC mean | converged/MC mean | fast/MC mean | noise of the mean | "
          "converged/MC worst (σ) | MC s |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for seed, (albedo, elevation, altitude) in enumerate(CASES):
        model = atmosphere.load_preset(args.preset).with_ground_albedo(albedo)
        sun = sky.sun_direction(elevation, 0.0)
        values = {name: sky.spectral_radiance(model, WAVELENGTHS, views, sun, altitude, multiple_scattering=setting,
                                              time_limit_s=float("inf"))
                  for name, setting in (("default", "accurate"), ("converged", CONVERGED), ("fast", "fast"),
                                        ("off", "off"))}
        started = time.perf_counter()
        mc = monte_carlo.radiance(model, WAVELENGTHS, views, sun, altitude, paths=args.paths, seed=100 + seed)
        seconds = time.perf_counter() - started
        sigma = mc.standard_error / mc.radiance
        ratios = {name: value / mc.radiance for name, value in values.items()}
        noise = float(np.sqrt((sigma ** 2).sum()) / sigma.size)
        worst = float(np.max(np.abs(ratios["converged"] - 1.0) / sigma))
        row = {"albedo": albedo, "sun_elevation_deg": elevation, "altitude_m": altitude, "mc_seconds": seconds,
               "noise_of_mean": noise, "worst_sigma": worst, "sigma": sigma.tolist(),
               **{f"{name}_mean": float(r.mean()) for name, r in ratios.items()},
               **{f"{name}_ratios": r.tolist() for name, r in ratios.items()}}
        rows.append(row)
        print(f"| {albedo} | {altitude / 1000:g} km | {elevation:g}° | {row['default_mean']:.3f} | "
              f"{row['converged_mean']:.3f} | {row['fast_mean']:.3f} | {noise:.3f} | {worst:.1f} | {seconds:.0f} |",
              flush=True)
    os.makedirs(os.path.join(BENCH, "out"), exist_ok=True)
    with open(os.path.join(BENCH, "out", "sky_ms_mc.json"), "w") as stream:
        json.dump({"paths": args.paths, "preset": args.preset, "rows": rows, "load": os.getloadavg()}, stream,
                  indent=1)


if __name__ == "__main__":
    main()
