"""Aerial perspective in Cycles: the methods measured on the card test and the default scene.

Usage (from the repository root)::

    .venv/bin/python bench/aerial_cycles.py            # cards (2 suns × 5 methods) + default scene
    .venv/bin/python bench/aerial_cycles.py --quick    # cards only, fewer methods
    .venv/bin/python bench/aerial_cycles.py --doc      # also rewrite docs/TRADEOFFS_CYCLES.md's section

Card test (the scene of tests/test_aerial_blender.py at 160×100, 16 samples, no denoising,
biased volumes): grey Lambertian cards 0.5, 2, 8 and 20 km away, lit by the baked sun and sky,
suns at 30° and 3° (aerosol ×1.5, as the default scene).  Every method is compared with
T·L_card + L_in, T and L_in the kernel's exact segment integral at each card pixel's own
direction and distance and L_card that pixel rendered without air (same seed):

* **compositor** — the add-on's method (skyaddon.aerial): the compositor hazes each pixel
  from its Position/Environment/Mist passes and the kernel's camera table;
* **shells K** — K camera-ray emission–absorption volumes, one per distance shell, driven
  by the same table (bench/aerial_shells.py): exact per sample, no noise, but every
  camera ray crosses 2K volume boundaries and every path carries a volume;
* **volume** — a participating medium with the atmosphere's height profiles and RGB
  coefficients, path traced by Cycles for camera rays (lit by the sun lamp and the sky
  texture), sky compensated for camera rays as for the shells.

Per card: error of the card's mean luminance, and the largest channel error over the card's
luminance.  Added noise: per card pixel, what two seeds differ by beyond the card's own
sampling noise seen through the air (T·(off A − off B)), RMS/√2 over the luminance.  Time:
the render's process CPU seconds (all threads; wall time is unreliable on the shared
machine), best of two, against the render without air.  The default scene (skyline-sunset
at the preview level's settings) is rendered with and without the compositor method,
alternating, to give the overhead the goal limits (≤ 15 %), and the same at the final
level's samples and bounces (at a quarter of its width: the cost is per pixel and sample).
"""
import argparse
import importlib
import os
import sys
import tempfile
import time

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
for path in (REPO, os.path.join(REPO, "tests"), os.path.join(REPO, "bench")):
    if path not in sys.path:   # scripts in bench/, run as `python bench/aerial_cycles.py`
        sys.path.insert(0, path)
os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="skyaddon-bench-user-"))

import bpy  # noqa: E402
import aerial_cards  # noqa: E402  (tests/aerial_cards.py: the card scene the tests use)
from addon_helpers import addon_module, enable_addon, read_render_result  # noqa: E402
from aerial_cards import CAMERA, DISTANCES  # noqa: E402

DOC_PATH = os.path.join(REPO, "docs", "TRADEOFFS_CYCLES.md")
SECTION = "## Aerial perspective"
WIDTH, HEIGHT, SAMPLES = 160, 100, 16


def _log(text):
    print(text, file=sys.stderr, flush=True)


def card_masks(scene, cards):
    rays = aerial_cards.pixel_rays(scene)
    return rays, [(distance, *aerial_cards.card_pixels(rays, distance, card)) for distance, card in cards]


def render(scene, seed, scratch):
    scene.cycles.seed = seed
    started = time.process_time()
    bpy.ops.render.render(write_still=False, scene=scene.name)
    seconds = time.process_time() - started
    return read_render_result(scene, os.path.join(scratch, "r.exr")), seconds


def measure_cards(quick, scratch, with_volume=False):
    root = enable_addon()
    aerial_kernel = importlib.import_module(root.__name__ + ".kernels.sky.aerial")
    aerial_table = importlib.import_module(root.__name__ + ".kernels.sky.aerial_table")
    spectra = importlib.import_module(root.__name__ + ".kernels.spectra")
    weights = importlib.import_module(root.__name__ + ".kernels.colour_space").luminance_weights()
    aerial_scene = addon_module("skyaddon.aerial.scene")
    import aerial_shells
    rows = []
    methods = ["compositor", "shells 8"] if quick else ["compositor", "shells 8", "shells 16"]
    if with_volume:
        methods.append("volume")
    for sun_elevation in (30.0, 3.0):
        scene, _grey, cards = aerial_cards.card_scene(sun_elevation, WIDTH, HEIGHT, SAMPLES, texture_width=1024)
        scene.cycles.volume_bounces = 0
        rays, masks = card_masks(scene, cards)
        atmosphere, sun, multiple = aerial_scene.scene_atmosphere(scene)
        wavelengths = spectra.default_wavelengths_nm(32)
        off = [render(scene, seed, scratch) for seed in (1, 2)]
        off_cpu = min(off[0][1], off[1][1])
        reference = []
        for distance, inside, t in masks:
            exact = aerial_kernel.aerial_perspective(atmosphere, wavelengths, CAMERA, rays[inside], t[inside], sun,
                                                     multiple_scattering=multiple)
            index = np.arange(inside.sum())
            reference.append((exact.transmittance_rgb[index, index], exact.inscattered_rgb[index, index]))
        for method in methods:
            started = time.perf_counter()
            if method == "compositor":
                aerial_scene.apply_aerial_perspective(scene, "ON")
            else:
                aerial_scene.apply_aerial_perspective(scene, "OFF")
                table = aerial_table.camera_table(atmosphere, wavelengths, CAMERA[2], sun, 1.25 * max(DISTANCES),
                                                  shells=int(method.split()[1]) if method.startswith("shells") else 16,
                                                  rows=64, multiple_scattering=multiple)
                atlas_array, layout = aerial_shells.atlas_pixels(table)
                if method.startswith("shells"):
                    _objects, atlas, phases, layout = aerial_shells.build_shells(scene, table, CAMERA)
                else:
                    atlas = aerial_shells._image("Aerial Table", atlas_array, aerial_shells.IMAGE_ROLE)
                    phases = aerial_shells._image("Aerial Phases", aerial_shells.phase_pixels(table.phases),
                                                  aerial_shells.IMAGE_ROLE + "_phase")
                    optics = importlib.import_module(root.__name__ + ".kernels.sky.optics").build_optics(
                        atmosphere, wavelengths)
                    matrix = importlib.import_module(root.__name__ + ".kernels.colour_space").spectral_to_rgb_matrix(
                        wavelengths)
                    aerial_shells.build_medium(scene, atmosphere, optics, matrix, CAMERA, 1.25 * max(DISTANCES),
                                               altitude_offset_m=float(scene.skyaddon.altitude_m))
                aerial_shells.compensate_world(scene.world, atlas, phases, layout, len(table.phases), sun)
            setup = time.perf_counter() - started
            runs = [render(scene, seed, scratch) for seed in (1, 2)]
            cpu = min(runs[0][1], runs[1][1])
            card_errors, channel_errors, noise = [], [], []
            for (distance, inside, _t), (transmittance, inscatter) in zip(masks, reference):
                expected = (transmittance * off[0][0][inside] + inscatter).mean(axis=0)
                got = runs[0][0][inside].mean(axis=0)
                luminance = expected @ weights
                card_errors.append(100 * (got @ weights / luminance - 1))
                channel_errors.append(100 * np.max(np.abs(got - expected)) / luminance)
                # The method's own noise: what the two seeds differ by beyond the card's own
                # sampling noise seen through the air, T·(off A − off B).
                difference = (runs[0][0][inside] - runs[1][0][inside]) @ weights
                card_noise = (transmittance * (off[0][0][inside] - off[1][0][inside])) @ weights
                added = max(0.0, np.mean(difference ** 2) - np.mean(card_noise ** 2)) / 2
                noise.append(100 * np.sqrt(added) / luminance)
            rows.append({"sun": sun_elevation, "method": method, "card_errors": card_errors,
                         "channel_errors": channel_errors, "noise": noise, "cpu": cpu, "off_cpu": off_cpu,
                         "setup": setup})
            _log(f"sun {sun_elevation:g}°, {method}: errors {np.round(card_errors, 2)} %, channels "
                 f"{np.round(channel_errors, 2)} %, noise {np.round(noise, 2)} %, render {cpu:.2f} s CPU "
                 f"(off {off_cpu:.2f} s), setup {setup:.2f} s")
            aerial_shells.remove_shells()
            scene.world.node_tree.nodes.clear()
            addon_module("skyaddon.sky").bake_and_apply_sky(scene)
    return rows


def measure_default_scene(width, height, repeats, scratch, quality="preview"):
    """({"off": (CPU s, wall s), "on": (CPU s, wall s)}, decision) for skyline-sunset at the
    ``quality`` level's settings and ``width`` × ``height``, the two alternating ``repeats``
    times (best of each)."""
    from skyaddon.batch_render import load_extension
    root = load_extension()
    pipeline = importlib.import_module(root.__name__ + ".skyaddon.pipeline")
    aerial_scene = importlib.import_module(root.__name__ + ".skyaddon.aerial.scene")
    request = pipeline.RenderRequest(scene_name="skyline-sunset", quality=quality, out_dir=scratch,
                                     width=width, height=height)
    plan = pipeline.validate(request)
    scene, _built = pipeline.build(request, plan)
    quiet = (lambda line: None)
    run = importlib.import_module(root.__name__ + ".skyaddon.pipeline.run")
    run.bake_sky(scene, quiet)
    clouds = run.bake_clouds(scene, request, quiet)
    run.setup_render(scene, request, plan, bool(clouds))
    timings = {"off": [], "on": []}
    decision = None
    aerial_scene._TABLES.clear()      # the first set-up builds the camera table, as a fresh run does
    for _ in range(repeats):
        for mode in ("OFF", "ON"):
            started = time.process_time()
            found = aerial_scene.apply_aerial_perspective(scene, mode)
            if mode == "ON":
                found["cpu_seconds"] = time.process_time() - started
                decision = decision or found
            wall = time.perf_counter()
            cpu = time.process_time()
            bpy.ops.render.render(write_still=False, scene=scene.name)
            timings[mode.lower()].append((time.process_time() - cpu, time.perf_counter() - wall))
    best = {key: (min(c for c, _w in values), min(w for _c, w in values)) for key, values in timings.items()}
    return best, decision


def _table(rows):
    lines = ["| sun | method | card error 0.5 / 2 / 8 / 20 km (luminance) | worst channel (of luminance) | "
             "added noise (pixel RMS / luminance) | render CPU s (no air) | added time | setup s |",
             "|---|---|---|---|---|---|---:|---:|"]
    for row in rows:
        errors = " / ".join(f"{e:+.2f} %" for e in row["card_errors"])
        added = 100 * (row["cpu"] / row["off_cpu"] - 1)
        lines.append(f"| {row['sun']:g}° | {row['method']} | {errors} | {max(row['channel_errors']):.2f} % | "
                     f"{max(row['noise']):.2f} % | {row['cpu']:.2f} ({row['off_cpu']:.2f}) | {added:+.0f} % | "
                     f"{row['setup']:.2f} |")
    return "\n".join(lines)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--doc", action="store_true")
    parser.add_argument("--scene-size", default="960x600", help="default-scene render size (preview: 960x600)")
    parser.add_argument("--final-size", default="480x300",
                        help="default-scene size at the final level's samples and bounces (final: 1920x1200; "
                             "the overhead is per sample and per pixel, so a quarter of the width measures it)")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--scene-only", action="store_true", help="only the default scene (no card test)")
    parser.add_argument("--with-volume", action="store_true",
                        help="also the participating medium (its card errors are not trustworthy: see the doc)")
    args = parser.parse_args(argv)
    scratch = tempfile.mkdtemp(prefix="skyaddon-bench-aerial-")
    load = ", ".join(f"{v:.1f}" for v in os.getloadavg())
    rows = [] if args.scene_only else measure_cards(args.quick, scratch, args.with_volume)
    if rows:
        print(f"Card test, {WIDTH}×{HEIGHT}, {SAMPLES} samples (load {load}):\n")
        print(_table(rows))
    lines = []
    if not args.quick:
        for quality, size, settings in (("preview", args.scene_size, "16 samples, 24 volume bounces, denoised"),
                                        ("final", args.final_size, "64 samples, 64 volume bounces, denoised")):
            width, height = (int(v) for v in size.split("x"))
            before = ", ".join(f"{v:.1f}" for v in os.getloadavg())
            best, decision = measure_default_scene(width, height, args.repeats, scratch, quality)
            (off_cpu, off_wall), (on_cpu, on_wall) = best["off"], best["on"]
            lines.append(f"- skyline-sunset at {width}×{height}, {quality} settings ({settings}), best of "
                         f"{args.repeats}: render {off_cpu:.1f} s CPU / {off_wall:.1f} s wall without air, "
                         f"{on_cpu:.1f} s / {on_wall:.1f} s with it (AUTO: on, haze {decision['haze']:.2f}, "
                         f"farthest {decision['farthest_m'] / 1000:.1f} km, {decision['clouds_hazed']} clouds hazed): "
                         f"{100 * (on_cpu / off_cpu - 1):+.1f} % CPU, {100 * (on_wall / off_wall - 1):+.1f} % wall; "
                         f"setting it up (decision, camera table, images, materials) the first time "
                         f"{decision['seconds']:.1f} s wall / {decision['cpu_seconds']:.1f} s CPU, "
                         f"{100 * ((on_cpu + decision['cpu_seconds']) / off_cpu - 1):+.1f} % CPU with it; "
                         f"load {before} before, {', '.join(f'{v:.1f}' for v in os.getloadavg())} after.")
            print("\n" + lines[-1], flush=True)
    scene_line = "\n".join(lines)
    if args.doc:
        if not rows or not lines:
            parser.error("--doc: needs the full run (no --quick, no --scene-only)")
        _write_doc(rows, scene_line, load)


CHOICE = """### The choice: the compositor (with the clouds in their own material)

- **Error.** The compositor's cards are within 0.2 % of the kernel's exact T·L + L_in at
  both suns (the goal is 3 %); what remains is the table's interpolation (docs/NUMERICS.md)
  and float32.  The shells are exact per sample too but carry the coarser distance model of
  K homogeneous shells: 0.9 % (K = 8) at a 30° sun, 2.7–3.7 % at 3°.
- **Time.** The compositor adds at most about 0.3 s to a 1.3 s card render (a per-pixel
  node graph after the render; −4 % to +23 % over runs at load 8–12, within the timing
  noise) and its setup (probe, table, images) takes 0.5–2 s; the shells add +400–1000 %:
  every camera ray crosses 2K volume boundaries and, the camera being inside a volume,
  Cycles initialises a volume stack for every camera sample by tracing through all of
  them.  On the default scene the whole method costs the figures above in CPU seconds
  (the work; wall seconds on the shared 2-core machine follow its load, which changed
  between the renders), almost all of it in the clouds' hazed material (camera rays
  evaluate the haze at every ray-marching step inside a cloud, three lookups in the
  cloud's slice of the table); the compositor alone costs about 1.5 %.
- **Noise.** The compositor adds 0.2–0.4 % of the cards' luminance (the Position of a
  pixel's first sample moves with the seed), the shells up to 2 % (absorption and emission
  only, no scattering to sample).
- **Clouds.** Volumes write no depth, so a pass composite alone cannot haze them; the
  add-on's own cloud material hazes each point for camera rays (scattering ×T, the air's
  light σt·L_in), which is per sample and anti-aliased, costs only where camera rays march
  through clouds, and keeps the clouds' lighting untouched.  The shells haze clouds by
  construction.
- **Limits of the compositor.** One distance per pixel (Cycles writes Position for the
  first sample only): an anti-aliased silhouette pixel hazes both its parts with one
  distance; reflections get the haze of the distance to the mirror.
- **A participating medium** path traced by Cycles (method (a): the atmosphere's profiles
  and RGB coefficients in a camera-ray volume, `bench/aerial_shells.py build_medium`,
  `--with-volume`) rendered +350–410 % slower with 2–39 % of the cards' luminance as noise
  per pixel (its scattering is sampled), and its far cards came out brighter than without
  any air even with all scattering turned into absorption — an artefact of the camera-ray
  medium under Cycles 5.0's biased volume integrator that was not resolved, so its card
  errors are not quoted.  It would give light shafts and cloud shadows in the air; at these
  costs it is not a default.
"""


def _write_doc(rows, scene_line, load):
    with open(DOC_PATH, encoding="utf-8") as handle:
        text = handle.read()
    if SECTION in text:
        start = text.index(SECTION)
        end = text.find("\n## ", start + 1)
        text = text[:start] + "{section}" + (text[end:] if end >= 0 else "")
    else:
        text = text.rstrip("\n") + "\n\n{section}\n"
    section = (f"{SECTION}\n\nWritten by `bench/aerial_cycles.py --doc` (load {load}; the method choice and "
               f"why: below the table).\n\n{_table(rows)}\n\n{scene_line}\n\n{CHOICE}")
    text = text.replace("{section}", section)
    from kernels import common
    common.write_text_atomic(DOC_PATH, text)


if __name__ == "__main__":
    main()
