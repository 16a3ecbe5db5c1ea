"""The cloud materials' closure layouts against the single-scattering integral (tests/cloud_box.py).

    .venv/bin/python bench/cloud_closures.py [--log-sigma 1] [--step-voxels 2] [--null] [--seeds 2]

Renders the box of tests/cloud_box.py with 0 volume bounces once per layout and seed and prints,
per layout, the render's CPU seconds (``getrusage``), the frame sums of opacity and radiance and
their offsets from the integral.  Layouts: ``plain`` (the plain cloud material: Volume Scatter +
Volume Absorption with the Mie phase, a Principled Volume with HG),
``coefficients`` (one Volume Coefficients closure, as in both branches of a hazed material),
``principled`` (a Principled Volume built here, HG only) and ``mix4`` (a Mix Shader on Is
Camera Ray of the plain material and Scatter + Absorption + Emission: three or four volume
closure nodes, over Cycles' static closure estimate of 64, so it warns "Maximum number of
closures exceeded"; the same medium as ``plain``).
"""
import argparse
import math
import os
import resource
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
for path in (os.path.join(HERE, "..", "tests"), os.path.join(HERE, "..")):
    if path not in sys.path:   # run as `python bench/cloud_closures.py`
        sys.path.insert(0, path)

import bpy  # noqa: E402
import numpy as np  # noqa: E402

import cloud_box  # noqa: E402
from addon_helpers import addon_module, enable_addon, reset_scene  # noqa: E402

LAYOUTS = ("plain", "coefficients", "principled", "mix4")


def _material(box, layout, phase, medium):
    materials = addon_module("skyaddon.clouds.materials")
    tree, output, density = cloud_box.box_material(box, materials, layout, phase, medium)
    if layout in ("plain", "coefficients"):
        return
    if layout == "principled":
        node = tree.nodes.new("ShaderNodeVolumePrincipled")
        node.inputs["Color"].default_value = (medium.albedo,) * 3 + (1.0,)
        node.inputs["Density"].default_value = 1.0
        node.inputs["Density Attribute"].default_value = materials.DENSITY_GRID
        node.inputs["Anisotropy"].default_value = medium.phase_g
        node.inputs["Absorption Color"].default_value = (0.0, 0.0, 0.0, 1.0)
        shader = node.outputs[0]
    else:
        plain = materials._cloud_shader(tree, density, medium, phase, False, (0, 0, 0), 0.0)
        scatter = tree.nodes.new("ShaderNodeVolumeScatter")
        scatter.inputs["Color"].default_value = (1.0, 1.0, 1.0, 1.0)
        scatter.phase = "MIE" if phase == "MIE" else "HENYEY_GREENSTEIN"
        if phase == "MIE":
            scatter.inputs["Diameter"].default_value = medium.droplet_diameter_um
        else:
            scatter.inputs["Anisotropy"].default_value = medium.phase_g
        tree.links.new(materials._math(tree, "MULTIPLY", density, medium.albedo), scatter.inputs["Density"])
        absorb = tree.nodes.new("ShaderNodeVolumeAbsorption")      # σa = σt·(1 − ϖ)
        absorb.inputs["Color"].default_value = (medium.albedo,) * 3 + (1.0,)
        tree.links.new(density, absorb.inputs["Density"])
        emission = tree.nodes.new("ShaderNodeEmission")
        emission.inputs["Color"].default_value = (0.0, 0.0, 0.0, 1.0)
        tree.links.new(density, emission.inputs["Strength"])
        hazed = materials._add(tree, materials._add(tree, scatter.outputs[0], absorb.outputs[0]), emission.outputs[0])
        path = tree.nodes.new("ShaderNodeLightPath")
        mix = tree.nodes.new("ShaderNodeMixShader")
        tree.links.new(path.outputs["Is Camera Ray"], mix.inputs["Fac"])
        tree.links.new(plain, mix.inputs[1])
        tree.links.new(hazed, mix.inputs[2])
        shader = mix.outputs[0]
    tree.links.new(shader, output.inputs["Volume"])


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--layouts", nargs="+", default=list(LAYOUTS), choices=LAYOUTS)
    parser.add_argument("--phase", choices=("MIE", "HG"), default="HG")
    parser.add_argument("--sigma-per-m", type=float, default=0.005, help="mean σt (0.005: τ = 1 across)")
    parser.add_argument("--log-sigma", type=float, default=0.0, help="log-normal spread of the voxels (0: uniform)")
    parser.add_argument("--albedo", type=float, default=0.9)
    parser.add_argument("--step-voxels", type=float, default=0.0, help="the box's step size in voxels (0: Cycles' auto, 1 voxel)")
    parser.add_argument("--null", action="store_true", help="null scattering instead of biased ray marching")
    parser.add_argument("--resolution", type=int, default=48)
    parser.add_argument("--samples", type=int, default=64)
    parser.add_argument("--seeds", type=int, default=1)
    parser.add_argument("--azimuth-deg", type=float, default=120.0)
    args = parser.parse_args(argv)
    if args.phase == "MIE" and "principled" in args.layouts:
        parser.error("--layouts: principled has no Mie phase")
    enable_addon()
    scene = reset_scene()
    folder = tempfile.mkdtemp(prefix="cloud-closures-")
    grid = cloud_box.density(args.sigma_per_m, args.log_sigma)
    box = cloud_box.build_scene(bpy, scene, grid, folder, args.resolution, args.azimuth_deg)
    box.data.render.step_size = args.step_voxels * cloud_box.VOXEL_M
    cycles = scene.cycles
    cycles.samples = args.samples
    cycles.volume_biased = not args.null
    cycles.volume_bounces = 0
    cycles.max_bounces = 4
    medium = cloud_box.medium_of(addon_module("kernels.clouds").CloudMedium(), args.albedo, 20.0, 0.85)
    mu = cloud_box.cos_theta(args.azimuth_deg)
    p = cloud_box.mie_fit(mu, 20.0) if args.phase == "MIE" else cloud_box.henyey_greenstein(mu, 0.85)
    radiance, opacity = cloud_box.single_scattering(grid, args.resolution, args.azimuth_deg, args.albedo, p)
    print(f"box: mean σt {args.sigma_per_m} m⁻¹ (τ {args.sigma_per_m * cloud_box.N * cloud_box.VOXEL_M:.2f} across), "
          f"log σ {args.log_sigma}, ϖ {args.albedo}, {args.phase}, cos θ {mu:.3f}; step {args.step_voxels or 1} voxel(s), "
          f"{'null scattering' if args.null else 'biased ray marching'}; {args.resolution}², {args.samples} samples × "
          f"{args.seeds} seeds; load {os.getloadavg()[0]:.2f}")
    print(f"integral: opacity sum {opacity.sum():.3f}, radiance sum {radiance.sum():.5g}")
    for layout in args.layouts:
        _material(box, layout, args.phase, medium)
        sums, cpu = [], 0.0
        for seed in range(args.seeds):
            cycles.seed = seed
            path = os.path.join(folder, f"{layout}-{seed}.exr")
            scene.render.filepath = path
            before = resource.getrusage(resource.RUSAGE_SELF)
            bpy.ops.render.render(write_still=True)
            after = resource.getrusage(resource.RUSAGE_SELF)
            cpu += after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
            image = bpy.data.images.load(path)
            pixels = np.empty(args.resolution ** 2 * 4, np.float32)
            image.pixels.foreach_get(pixels)
            bpy.data.images.remove(image)
            pixels = pixels.reshape(args.resolution, args.resolution, 4).astype(np.float64)
            sums.append((pixels[..., 3].sum(), pixels[..., :3].mean(axis=-1).sum()))
        alpha, light = np.mean(sums, axis=0)
        spread = np.std([s[1] for s in sums], ddof=1) / math.sqrt(len(sums)) if len(sums) > 1 else float("nan")
        print(f"{layout:20s} cpu {cpu / args.seeds:5.2f} s/render  opacity {alpha:8.3f} ({alpha / opacity.sum() - 1:+.2%})  "
              f"radiance {light:.5g} ± {spread:.2g} ({light / radiance.sum() - 1:+.2%})", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
