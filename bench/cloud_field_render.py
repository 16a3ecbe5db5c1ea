"""Where a cloud field's render time goes: one variable at a time on a saved scene.

Render a field scene once with ``--save-blend`` (for instance ``python -m skyaddon render
--scene cumulus-field-afternoon --quality preview --width 240 --height 150 --samples 4
--save-blend field.blend``), then::

    .venv/bin/python bench/cloud_field_render.py field.blend --variants baseline no-haze ...

Each variant opens the saved scene in its own process, changes one thing and renders it; the
figure is the render's CPU time (user + system, all Cycles threads, ``getrusage``), since on a
shared machine the wall time measures the others' load.  Beside it the image's statistics
(display-referred PNG, 0-1): the mean of the upper half (the clouds and the sky) and, against
the first variant, the mean absolute difference and the difference of the upper means.
(Before 2026-12-24 the rows were taken bottom-up, so the "upper mean" of the figures measured
with it until then, in docs/BENCHMARKS.md, is the image's lower half: the horizon's clouds, the
skyline and its reflection.)  ``rows-sky`` and ``rows-lower`` render only the upper or the
lower half of the frame, to see where the time goes.
"""
import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
EXTENSION = None


def _cpu_seconds():
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def _field_volumes(bpy):
    return [o for o in bpy.context.scene.objects if o.get("skyaddon_role") == "field_volume"]


def _camera_distance(bpy, obj):
    cam = bpy.context.scene.camera.matrix_world.translation
    box = [obj.matrix_world @ __import__("mathutils").Vector(c) for c in obj.bound_box]
    centre = sum(box, __import__("mathutils").Vector()) / 8.0
    return (centre - cam).length


def _set(path, value):
    def change(bpy):
        target = bpy.context.scene
        *head, last = path.split(".")
        for part in head:
            target = getattr(target, part)
        setattr(target, last, value)
    return change


def _hide_far(limit_m):
    def change(bpy):
        for obj in _field_volumes(bpy):
            if _camera_distance(bpy, obj) > limit_m:
                obj.hide_render = True
    return change


def _hide_near(limit_m):
    def change(bpy):
        for obj in _field_volumes(bpy):
            if _camera_distance(bpy, obj) <= limit_m:
                obj.hide_render = True
    return change


def _addon(name):
    import importlib
    return importlib.import_module(EXTENSION.__name__ + "." + name)


def _no_haze(bpy):
    """The field's materials rebuilt without aerial perspective (the plain cloud shader)."""
    materials = _addon("skyaddon.clouds.materials")
    cloud_kernel = _addon("kernels.clouds")
    for material in bpy.data.materials:
        if material.get("skyaddon_role") == materials.MATERIAL_ROLE and material.get("skyaddon_medium"):
            medium = cloud_kernel.CloudMedium(**json.loads(material["skyaddon_medium"]))
            materials._build_material(material, medium, material.get("skyaddon_phase", "MIE"), False)


def _coefficients_only(bpy):
    """The field's materials as the plain branch of the hazed ones alone: one Volume
    Coefficients closure, no aerial perspective, no Mix Shader."""
    materials = _addon("skyaddon.clouds.materials")
    cloud_kernel = _addon("kernels.clouds")
    for material in bpy.data.materials:
        if material.get("skyaddon_role") == materials.MATERIAL_ROLE and material.get("skyaddon_medium"):
            medium = cloud_kernel.CloudMedium(**json.loads(material["skyaddon_medium"]))
            tree = material.node_tree
            tree.nodes.clear()
            output = tree.nodes.new("ShaderNodeOutputMaterial")
            density = tree.nodes.new("ShaderNodeAttribute")
            density.attribute_type = "GEOMETRY"
            density.attribute_name = materials.DENSITY_GRID
            shader = materials._coefficients_shader(tree, density.outputs["Fac"], medium,
                                                    material.get("skyaddon_phase", "MIE"), False, (0, 0, 0), 0.0,
                                                    None, None)
            tree.links.new(shader, output.inputs["Volume"])


def _lighting_scatter_absorption(bpy, own_lookup=False):
    """The hazed field materials' lighting branch (every ray but camera rays) as Volume Scatter
    + Volume Absorption instead of one Volume Coefficients closure; camera rays unchanged.
    ``own_lookup``: the lighting branch reads the grid through an Attribute node of its own."""
    materials = _addon("skyaddon.clouds.materials")
    cloud_kernel = _addon("kernels.clouds")
    for material in bpy.data.materials:
        if material.get("skyaddon_role") != materials.MATERIAL_ROLE or not material.get("skyaddon_medium"):
            continue
        tree = material.node_tree
        mix = next((n for n in tree.nodes if n.bl_idname == "ShaderNodeMixShader"), None)
        if mix is None:
            continue
        medium = cloud_kernel.CloudMedium(**json.loads(material["skyaddon_medium"]))
        if own_lookup:
            node = tree.nodes.new("ShaderNodeAttribute")
            node.attribute_type = "GEOMETRY"
            node.attribute_name = materials.DENSITY_GRID
            density = node.outputs["Fac"]
        else:
            density = next(n for n in tree.nodes if n.bl_idname == "ShaderNodeAttribute").outputs["Fac"]
        plain = materials._cloud_shader(tree, density, medium, material.get("skyaddon_phase", "MIE"), False,
                                        (0, 0, 0), 0.0)
        tree.links.new(plain, mix.inputs[1])


def _lighting_transparent(bpy):
    """Check of the two branches: every ray but camera rays sees no cloud."""
    for material in bpy.data.materials:
        tree = material.node_tree
        mix = next((n for n in tree.nodes if n.bl_idname == "ShaderNodeMixShader"), None) if tree else None
        if mix is not None and material.get("skyaddon_medium"):
            absorb = tree.nodes.new("ShaderNodeVolumeAbsorption")
            absorb.inputs["Density"].default_value = 0.0
            tree.links.new(absorb.outputs[0], mix.inputs[1])


def _world_sampling(method):
    def change(bpy):
        """The world's light sampling (NONE: the sky reached only by scattered rays; unbiased)."""
        bpy.context.scene.world.cycles.sampling_method = method
    return change


def _volume_sampling(method):
    def change(bpy):
        """The field materials' volume sampling method (DISTANCE, EQUIANGULAR, MULTIPLE_IMPORTANCE)."""
        for material in bpy.data.materials:
            if material.get("skyaddon_medium"):
                material.cycles.volume_sampling = method
    return change


def _hg(bpy):
    """The field's materials with a Henyey-Greenstein lobe instead of Cycles' Mie fit."""
    for material in bpy.data.materials:
        for node in material.node_tree.nodes if material.node_tree else ():
            if node.bl_idname in ("ShaderNodeVolumeCoefficients", "ShaderNodeVolumeScatter") and node.phase == "MIE":
                node.phase = "HENYEY_GREENSTEIN"
                node.inputs["Anisotropy"].default_value = 0.85


def _obj_flag(name, value):
    def change(bpy):
        for obj in _field_volumes(bpy):
            setattr(obj, name, value)
    return change


def _precision(value):
    def change(bpy):
        for obj in _field_volumes(bpy):
            obj.data.render.precision = value
    return change


def _aerial_setup(bpy):
    """Aerial perspective set up again by this checkout's code (its cloud materials rebuilt)."""
    _addon("skyaddon.aerial.scene").apply_aerial_perspective(bpy.context.scene, "ON")


def _aerial_setup_slices(bpy):
    """As aerial-setup, the field clouds then hazed from their sectors' slices (per point)
    instead of their own air (the air keys removed, the materials rebuilt)."""
    _aerial_setup(bpy)
    keys = _addon("skyaddon.aerial.state").AIR_KEYS.values()
    for obj in _field_volumes(bpy):
        for key in keys:
            if key in obj:
                del obj[key]
    _addon("skyaddon.clouds.materials").apply_cloud_render_settings(bpy.context.scene)


def _border(y_min, y_max):
    def change(bpy):
        """Render only the rows between y_min and y_max (fractions of the height, 0 = bottom)."""
        render = bpy.context.scene.render
        render.use_border, render.use_crop_to_border = True, False
        render.border_min_x, render.border_max_x = 0.0, 1.0
        render.border_min_y, render.border_max_y = y_min, y_max
    return change


def _jitter(bpy):
    """Each field volume moved by its own fraction (0.1-0.9) of a voxel along each axis, so
    that no two volumes' boundary faces lie in one plane."""
    import random
    generator = random.Random(1)
    for obj in _field_volumes(bpy):
        grids = obj.data.grids
        grids.load()
        voxel = min(abs(grids[0].matrix_object[i][i]) for i in range(3))
        for axis in range(3):
            obj.location[axis] += voxel * generator.uniform(0.1, 0.9)


def _field_step(voxels):
    def change(bpy):
        """Each field volume's own step size, ``voxels`` of its grid (as field_step_rate sets)."""
        for obj in _field_volumes(bpy):
            grids = obj.data.grids
            grids.load()
            matrix = grids[0].matrix_object
            voxel = min(abs(matrix[i][i]) for i in range(3))
            obj.data.render.step_size = voxels * voxel
    return change


VARIANTS = {
    "field-step-2": _field_step(2.0),
    "field-step-3": _field_step(3.0),
    "field-step-4": _field_step(4.0),
    "field-step-1": _field_step(1.0),
    "lighting-scatter-absorption": _lighting_scatter_absorption,
    "lighting-transparent": _lighting_transparent,
    "lighting-scatter-absorption-own-lookup": lambda bpy: _lighting_scatter_absorption(bpy, own_lookup=True),
    "transparent-bounces-16": _set("cycles.transparent_max_bounces", 16),
    "samples-8": _set("cycles.samples", 8),
    "world-sampling-none": _world_sampling("NONE"),
    "volume-sampling-distance": _volume_sampling("DISTANCE"),
    "samples-10": _set("cycles.samples", 10),
    "samples-12": _set("cycles.samples", 12),
    "samples-64": _set("cycles.samples", 64),
    "adaptive-threshold-0.1": _set("cycles.adaptive_threshold", 0.1),
    "adaptive-threshold-0.2": _set("cycles.adaptive_threshold", 0.2),
    "aerial-setup-slices": _aerial_setup_slices,
    "aerial-setup": _aerial_setup,
    "baseline": lambda bpy: None,
    "no-haze": _no_haze,
    "coefficients-only": _coefficients_only,
    "hg-phase": _hg,
    "no-shadow": _obj_flag("visible_shadow", False),
    "volume-bounces-0": _set("cycles.volume_bounces", 0),
    "volume-bounces-2": _set("cycles.volume_bounces", 2),
    "volume-bounces-8": _set("cycles.volume_bounces", 8),
    "max-bounces-8": _set("cycles.max_bounces", 8),
    "light-tree-off": _set("cycles.use_light_tree", False),
    "null-scattering": _set("cycles.volume_biased", False),
    "step-rate-2": _set("cycles.volume_step_rate", 2.0),
    "step-rate-4": _set("cycles.volume_step_rate", 4.0),
    "max-steps-128": _set("cycles.volume_max_steps", 128),
    "max-steps-64": _set("cycles.volume_max_steps", 64),
    "max-steps-256": _set("cycles.volume_max_steps", 256),
    "max-steps-512": _set("cycles.volume_max_steps", 512),
    "max-steps-2048": _set("cycles.volume_max_steps", 2048),
    "max-steps-16": _set("cycles.volume_max_steps", 16),
    "max-steps-4": _set("cycles.volume_max_steps", 4),
    "rows-sky": _border(0.5, 1.0),
    "jitter": _jitter,
    "max-steps-1024": _set("cycles.volume_max_steps", 1024),
    "rows-lower": _border(0.0, 0.5),
    "precision-half": _precision("HALF"),
    "compositor-off": _set("render.use_compositing", False),
    "denoise-off": _set("cycles.use_denoising", False),
    "adaptive-off": _set("cycles.use_adaptive_sampling", False),
    "hide-far-10km": _hide_far(10000.0),
    "hide-far-20km": _hide_far(20000.0),
    "hide-near-10km": _hide_near(10000.0),
    "hide-field": _obj_flag("hide_render", True),
}


def worker(blend, variant, png, width, height, samples, threads):
    sys.path.insert(0, REPO)
    os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="bench-field-render-"))
    import bpy
    from skyaddon import batch_render
    global EXTENSION
    EXTENSION = batch_render.load_extension()
    bpy.ops.wm.open_mainfile(filepath=blend)
    scene = bpy.context.scene
    if width:
        scene.render.resolution_x, scene.render.resolution_y = width, height
    if samples:
        scene.cycles.samples = samples
        scene.cycles.adaptive_min_samples = min(scene.cycles.adaptive_min_samples, samples)
    if threads:
        scene.render.threads_mode = "FIXED"
        scene.render.threads = threads
    for name in variant.split("+"):
        VARIANTS[name](bpy)
    scene.render.filepath = png
    scene.render.image_settings.file_format = "PNG"
    shown = sum(1 for o in _field_volumes(bpy) if not o.hide_render)
    started, cpu = time.perf_counter(), _cpu_seconds()
    bpy.ops.render.render(write_still=True)
    seconds, cpu = time.perf_counter() - started, _cpu_seconds() - cpu
    image = bpy.data.images.load(png)
    w, h = image.size
    import numpy as np
    pixels = np.empty(w * h * 4, dtype=np.float32)
    image.pixels.foreach_get(pixels)
    np.save(png + ".npy", pixels.reshape(h, w, 4)[::-1, :, :3])     # Blender's rows run bottom-up
    return dict(variant=variant, wall_s=seconds, cpu_s=cpu, volumes_shown=shown,
                peak_rss_mib=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("blend")
    parser.add_argument("--variants", nargs="+", default=["baseline"],
                        help="names joined by '+' change several things: " + ", ".join(VARIANTS))
    parser.add_argument("--width", type=int, default=0)
    parser.add_argument("--height", type=int, default=0)
    parser.add_argument("--samples", type=int, default=0)
    parser.add_argument("--threads", type=int, default=0,
                        help="Cycles threads (default: the file's); 1 keeps CPU time free of threads waiting "
                             "for each other on a loaded machine")
    parser.add_argument("--repeat", type=int, default=1, help="render the variant list this many times, "
                        "interleaved (the machine's load drifts)")
    parser.add_argument("--out", default=tempfile.mkdtemp(prefix="field-render-"))
    parser.add_argument("--worker", nargs=2, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        print("RESULT " + json.dumps(worker(args.blend, args.worker[0], args.worker[1], args.width, args.height,
                                            args.samples, args.threads)))
        return 0
    for name in args.variants:
        for part in name.split("+"):
            if part not in VARIANTS:
                parser.error(f"--variants: unknown variant {part!r}")
    import numpy as np
    os.makedirs(args.out, exist_ok=True)
    first = None
    print(f"load {os.getloadavg()[0]:.1f}", flush=True)
    for name in args.variants * args.repeat:
        png = os.path.join(args.out, name.replace("+", "_") + ".png")
        command = [sys.executable, os.path.abspath(__file__), args.blend, "--worker", name, png,
                   "--width", str(args.width), "--height", str(args.height), "--samples", str(args.samples),
                   "--threads", str(args.threads)]
        done = subprocess.run(command, capture_output=True, text=True, timeout=3600)
        lines = [line for line in done.stdout.splitlines() if line.startswith("RESULT ")]
        if not lines:
            print(f"{name}: failed\n{done.stdout[-2000:]}\n{done.stderr[-2000:]}", flush=True)
            continue
        result = json.loads(lines[-1][len("RESULT "):])
        image = np.load(png + ".npy")
        upper = float(image[: image.shape[0] // 2].mean())
        if first is None:
            first = (image, upper)
        diff = float(np.abs(image - first[0]).mean())
        print(f"{name:28s} cpu {result['cpu_s']:7.1f} s  wall {result['wall_s']:6.1f} s  volumes "
              f"{result['volumes_shown']:3d}  upper mean {upper:.4f} ({upper - first[1]:+.4f})  "
              f"mean |diff| {diff:.4f}  rss {result['peak_rss_mib']:.0f} MiB  load {os.getloadavg()[0]:.1f}",
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
