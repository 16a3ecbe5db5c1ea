"""Sky bake benchmark: wall time (NumPy and C) and error against a converged reference.

Prints one table row per texture size × wavelengths × view steps: the bake's wall time
with the NumPy path and with the C path (cold: transmittance LUT rebuilt every time, best
of 3), and its error against a converged reference (direct march of each sampled pixel
direction, 256 steps, sun optical depth integrated directly, 96 wavelengths): relative
luminance error (mean / 99th percentile / max over upper-hemisphere pixels) and CIEDE2000
of the display image (exposure so the reference's mean luminance is 0.18, clipped,
Rec.709 → CIE Lab D65).  In the same run it times Blender's own Single and Multiple
Scattering sky precompute through bpy (render of a 1×1 image with the sky world minus
the same render with a flat world) and prints our C times as ratios to them.

    .venv/bin/python bench/sky.py            # full table (~1-2 minutes on 2 cores)
    .venv/bin/python bench/sky.py --quick    # fewer rows
"""
import argparse
import os
import platform
import sys
import time

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO not in sys.path:  # a script in bench/, run as `python bench/sky.py` (not the add-on)
    sys.path.insert(0, REPO)

from kernels import atmosphere, colour_space, sky  # noqa: E402
from kernels.sky import optical_depth  # noqa: E402

REFERENCE_SAMPLES = 600
SUN_ELEVATIONS = (5.0, 30.0)


def reference_pixels(width, height, count, rng):
    """Random upper-hemisphere pixels plus every column band of the horizon row."""
    rows = rng.integers(0, height // 2, count)
    cols = rng.integers(0, width, count)
    rows[: count // 10] = height // 2 - 1
    return rows, cols


def reference_rgb(model, sun_dir, width, height, rows, cols):
    wavelengths = np.linspace(360, 830, 96)
    directions = sky.equirect_directions(width, height)[rows, cols]
    radiance = sky.spectral_radiance(model, wavelengths, directions, sun_dir, 0.0, view_steps=256,
                                     sun_transmittance="direct", sun_steps=128, backend="numpy")
    return radiance @ colour_space.spectral_to_rgb_matrix(wavelengths).T


def display_lab(rgb, exposure):
    import colour

    display = np.clip(rgb * exposure, 0.0, 1.0)
    xyz = colour.RGB_to_XYZ(display, colour.RGB_COLOURSPACES["ITU-R BT.709"], apply_cctf_decoding=False)
    return colour.XYZ_to_Lab(xyz, colour.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"])


def errors(image, rows, cols, reference):
    import colour

    weights = colour_space.luminance_weights()
    got = image[rows, cols].astype(np.float64)
    luminance_ref = reference @ weights
    floor = 1e-4 * luminance_ref.max()
    relative = np.abs(got @ weights - luminance_ref) / np.maximum(luminance_ref, floor)
    exposure = 0.18 / max(luminance_ref.mean(), 1e-30)
    delta_e = colour.delta_E(display_lab(got, exposure), display_lab(reference, exposure), method="CIE 2000")
    return relative, delta_e


def timed_bake(model, sun_dir, width, height, wavelengths, steps, backend, repeats=3):
    best = float("inf")
    image = None
    for _ in range(repeats):
        optical_depth.clear_lut_cache()
        started = time.perf_counter()
        image = sky.bake_equirect(model, sun_dir, width, height, wavelengths=np.linspace(360, 830, wavelengths),
                                  view_steps=steps, backend=backend).image
        best = min(best, time.perf_counter() - started)
    return best, image


def blender_precompute_seconds(sky_type, repeats=3):
    """Seconds Blender spends precomputing its sky texture (render with sky − render without)."""
    import bpy

    def render(use_sky, elevation):
        bpy.ops.wm.read_homefile(use_empty=True)
        scene = bpy.context.scene
        scene.render.engine = "CYCLES"
        scene.cycles.device = "CPU"
        scene.cycles.samples = 1
        scene.cycles.use_denoising = False
        scene.render.resolution_x = scene.render.resolution_y = 1
        world = bpy.data.worlds.new("bench")
        scene.world = world
        world.cycles.sampling_method = "NONE"
        nodes = world.node_tree.nodes
        background = nodes.get("Background") or nodes.new("ShaderNodeBackground")
        output = nodes.get("World Output") or nodes.new("ShaderNodeOutputWorld")
        world.node_tree.links.new(background.outputs["Background"], output.inputs["Surface"])
        if use_sky:
            texture = nodes.new("ShaderNodeTexSky")
            texture.sky_type = sky_type
            texture.sun_elevation = elevation
            world.node_tree.links.new(texture.outputs["Color"], background.inputs["Color"])
        camera = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
        scene.collection.objects.link(camera)
        scene.camera = camera
        started = time.perf_counter()
        bpy.ops.render.render(write_still=False)
        return time.perf_counter() - started

    render(True, 0.3)  # warm up Cycles itself
    with_sky = min(render(True, 0.2 + 0.05 * i) for i in range(repeats))
    without = min(render(False, 0.0) for _ in range(repeats))
    return max(with_sky - without, 0.0), with_sky, without


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    model = atmosphere.load_preset("earth-clear")
    rng = np.random.default_rng(0)
    configs = [((512, 256), 32, 32), ((2048, 1024), 32, 32)] if args.quick else [
        ((512, 256), 16, 16), ((512, 256), 32, 32), ((512, 256), 48, 64),
        ((2048, 1024), 16, 16), ((2048, 1024), 32, 32), ((2048, 1024), 48, 64)]
    references = {}
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}, NumPy {np.__version__}")
    print("preset earth-clear, observer at sea level, sun azimuth 250°; timings best of 3, LUT rebuilt each time")
    print()
    header = (f"{'size':>10} {'wl':>3} {'steps':>5} | {'numpy s':>8} {'C s':>7} | "
              f"{'rel err mean':>12} {'p99':>7} {'max':>7} | {'dE00 mean':>9} {'p99':>6}")
    print(header)
    print("-" * len(header))
    c_times = {}
    for (width, height), wavelengths, steps in configs:
        relative_all, delta_all = [], []
        numpy_time = c_time = 0.0
        for elevation in SUN_ELEVATIONS:
            sun_dir = sky.sun_direction(elevation, 250.0)
            key = (width, height, elevation)
            if key not in references:
                rows, cols = reference_pixels(width, height, REFERENCE_SAMPLES, rng)
                references[key] = (rows, cols, reference_rgb(model, sun_dir, width, height, rows, cols))
            rows, cols, reference = references[key]
            t_numpy, _ = timed_bake(model, sun_dir, width, height, wavelengths, steps, "numpy", repeats=1)
            t_c, image = timed_bake(model, sun_dir, width, height, wavelengths, steps, "c")
            numpy_time = max(numpy_time, t_numpy)
            c_time = max(c_time, t_c)
            relative, delta_e = errors(image, rows, cols, reference)
            relative_all.append(relative)
            delta_all.append(delta_e)
        relative = np.concatenate(relative_all)
        delta_e = np.concatenate(delta_all)
        c_times[(width, height, wavelengths, steps)] = c_time
        print(f"{width:>5}x{height:<4} {wavelengths:>3} {steps:>5} | {numpy_time:8.3f} {c_time:7.3f} | "
              f"{relative.mean():12.4%} {np.percentile(relative, 99):7.3%} {relative.max():7.3%} | "
              f"{delta_e.mean():9.3f} {np.percentile(delta_e, 99):6.3f}")
    print("(times: the slower of the two sun elevations; errors: both elevations pooled)")
    print()
    print("Blender 5.0 built-in sky precompute (through bpy, same run):")
    blender = {}
    for sky_type in ("SINGLE_SCATTERING", "MULTIPLE_SCATTERING"):
        seconds, with_sky, without = blender_precompute_seconds(sky_type)
        blender[sky_type] = seconds
        print(f"  {sky_type:<20} {seconds:.3f} s  (render {with_sky:.3f} s with sky, {without:.3f} s without)")
    ours = c_times.get((512, 256, 32, 32))
    big = c_times.get((2048, 1024, 32, 32))
    print()
    if ours is not None:
        for sky_type, seconds in blender.items():
            ratio = ours / seconds if seconds > 0 else float("inf")
            print(f"  our 512x256 (32 wl, 32 steps, C) / Blender {sky_type.lower()}: {ratio:.2f}")
    if big is not None:
        print(f"  our 2048x1024 (32 wl, 32 steps, C): {big:.3f} s")


if __name__ == "__main__":
    main()
