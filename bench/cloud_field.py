"""Cloud field benchmark: generation, a preview-level bake at scale, realism against
observations, and one Volume per cloud against merged grids in Cycles.

    .venv/bin/python bench/cloud_field.py                 # everything (about 10 minutes)
    .venv/bin/python bench/cloud_field.py --skip-render   # kernels only
    .venv/bin/python bench/cloud_field.py --seeds 1       # one realism field
    .venv/bin/python bench/cloud_field.py --skip-realism  # scale and render only

1. **Scale.**  A 20 km × 20 km cumulus field at coverage 0.3 (seed 1) is generated and baked
   at preview level: the camera of the ``cumulus-field-afternoon`` scene (on the ground at
   the field's south edge, 960×600, 54.4° wide), voxels of one pixel at each cloud's nearest
   point (rounded down to powers of √2, at least 1/8 of the cloud), clouds outside the view
   or beyond 60 km skipped, on 2 threads.  Each step runs in its own subprocess, so its peak
   resident memory (ru_maxrss) is its own.
2. **Realism.**  The same field for each seed of ``--seeds``, baked at 40 m everywhere (no
   culling), measured from the grids (kernels/clouds/realism.py): coverage, the area–perimeter
   dimension D (Lovejoy 1982: 1.35), the size exponent b (asked 1.7; also that of the sizes
   drawn, before the bake), and per type σt, τ and the base's flatness; then a stratocumulus
   deck, an altocumulus layer and a cirrus field.
3. **Per-cloud vs merged** (bpy, same run): the preview bake's volumes as one Volume object per
   cloud, as merged grids (one per voxel size and medium) and as merged grids split by 5° of
   camera azimuth (what the add-on uses: one aerial-perspective slice each), each rendered at 480×300 with
   16 samples, 24 volume bounces and biased volume ray marching (the preview level's
   integrator) under a sun and a uniform sky; sync and render time from Cycles.

Prints Markdown tables (docs/BENCHMARKS.md, "Cloud fields").
"""
from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO not in sys.path:  # a script in bench/, run as `python bench/cloud_field.py` (not the add-on)
    sys.path.insert(0, REPO)

SECTOR_DEG = 5.0   # the add-on's merged grids: one per voxel size, medium and 5° of azimuth
FIELD = dict(region_size_m=(20000.0, 20000.0), types=(("cumulus", 1.0),), coverage=0.3)
CAMERA = dict(location_m=(0.0, -10000.0, 30.0), look_at_m=(0.0, 0.0, 1900.0), fov_deg=54.43,
              resolution=(960, 600), far_m=60000.0)


def _peak_rss_bytes():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def _cpu_seconds():
    """User + system CPU time of this process, all threads (on a busy shared machine the
    wall time measures the other jobs too; CPU time / 2 is the wall time on 2 idle cores)."""
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def _spec(seed, **changes):
    from kernels.clouds.population import FieldSpec
    arguments = dict(FIELD, seed=seed)
    arguments.update(changes)
    return FieldSpec(**arguments)


def worker_generate(seed, path):
    from kernels.clouds.population import generate_field, write_field
    started, cpu = time.perf_counter(), _cpu_seconds()
    field = generate_field(_spec(seed))
    seconds = time.perf_counter() - started
    write_field(field, path)
    return dict(seconds=seconds, cpu_seconds=_cpu_seconds() - cpu, clouds=len(field.clouds),
                peak_rss=_peak_rss_bytes(),
                elements=sum(len(c.description.elements) for c in field.clouds))


def worker_bake(field_path, out_dir, mode, voxel, merge_azimuth_deg=None, cache_dir=None):
    from kernels.clouds import field_bake
    from kernels.clouds.population import read_field
    from kernels.clouds.visibility import PinholeCamera
    from kernels.openvdb_module import get_openvdb
    get_openvdb()
    field = read_field(field_path)
    camera = None
    if voxel is None:
        camera = PinholeCamera.look_at(CAMERA["location_m"], CAMERA["look_at_m"], math.radians(CAMERA["fov_deg"]),
                                       CAMERA["resolution"], CAMERA["far_m"])
    started, cpu = time.perf_counter(), _cpu_seconds()
    plan = field_bake.plan_field_bake(field, voxel_size_m=voxel, camera=camera)
    index = field_bake.bake_field(field, out_dir, plan, mode=mode, merge_azimuth_deg=merge_azimuth_deg,
                                  cache_dir=cache_dir)
    report = index["report"]
    report["wall_seconds"] = time.perf_counter() - started
    report["cpu_seconds"] = _cpu_seconds() - cpu
    report["volumes"] = len(index["volumes"])
    report["peak_rss_bytes"] = _peak_rss_bytes()
    return report


def worker_realism(seed, kind):
    from kernels.clouds import field_bake, realism
    from kernels.clouds.population import generate_field
    specs = {"cumulus": (_spec(seed), 40.0),
             "stratocumulus": (_spec(seed, types=(("stratocumulus", 1.0),), coverage=0.85,
                                     region_size_m=(12000.0, 12000.0)), 30.0),
             "altocumulus": (_spec(seed, types=(("altocumulus", 1.0),), coverage=0.4,
                                   region_size_m=(12000.0, 12000.0)), 30.0),
             "cirrus": (_spec(seed, types=(("cirrus", 1.0),), coverage=0.3, region_size_m=(30000.0, 30000.0),
                              shear_tilt_deg=20.0), 100.0)}
    spec, voxel = specs[kind]
    field = generate_field(spec)
    with tempfile.TemporaryDirectory() as out:
        field_bake.bake_field(field, out, field_bake.plan_field_bake(field, voxel_size_m=voxel))
        result = realism.field_realism(field, out, voxel)
    result["clouds"] = len(field.clouds)
    result["coverage_asked"] = spec.coverage
    if math.isfinite(result.get("size_exponent", math.nan)):   # the sizes drawn, before the bake
        result["size_exponent_drawn"] = realism.power_law_exponent(
            [c.size_m for c in field.clouds], *spec.size_range_m(spec.types[0][0]))[0]
    return result


def worker_render(out_dir, mode, width, height, samples):
    """Render the volumes of a field bake (index.json in ``out_dir``) in Cycles; seconds."""
    os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="bench-field-"))
    import bpy
    import mathutils
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    with open(os.path.join(out_dir, "index.json"), encoding="utf-8") as handle:
        index = json.load(handle)
    materials = {}
    for number, volume in enumerate(index["volumes"]):
        data = bpy.data.volumes.new(f"v{number}")
        data.filepath = os.path.join(out_dir, volume["file"])
        data.render.space = "WORLD"
        obj = bpy.data.objects.new(f"v{number}", data)
        scene.collection.objects.link(obj)
        key = json.dumps(volume["medium"], sort_keys=True)
        if key not in materials:
            material = bpy.data.materials.new(f"m{len(materials)}")
            tree = material.node_tree
            tree.nodes.clear()
            shader = tree.nodes.new("ShaderNodeVolumePrincipled")
            albedo = volume["medium"]["albedo"]
            shader.inputs["Color"].default_value = (albedo, albedo, albedo, 1.0)
            shader.inputs["Density"].default_value = 1.0
            shader.inputs["Anisotropy"].default_value = volume["medium"]["phase_g"]
            shader.inputs["Absorption Color"].default_value = (0.0, 0.0, 0.0, 1.0)
            output = tree.nodes.new("ShaderNodeOutputMaterial")
            tree.links.new(shader.outputs[0], output.inputs["Volume"])
            materials[key] = material
        data.materials.append(materials[key])
    camera_data = bpy.data.cameras.new("camera")
    camera_data.lens, camera_data.sensor_width, camera_data.clip_end = 35.0, 36.0, 200000.0
    camera = bpy.data.objects.new("camera", camera_data)
    eye = mathutils.Vector(CAMERA["location_m"])
    direction = mathutils.Vector(CAMERA["look_at_m"]) - eye
    camera.matrix_world = mathutils.Matrix.LocRotScale(eye, direction.to_track_quat("-Z", "Y"), None)
    scene.collection.objects.link(camera)
    scene.camera = camera
    sun = bpy.data.objects.new("sun", bpy.data.lights.new("sun", "SUN"))
    sun.data.energy = 5.0
    sun.rotation_euler = (math.radians(50.0), 0.0, math.radians(30.0))
    scene.collection.objects.link(sun)
    world = bpy.data.worlds.new("world")
    world.color = (0.3, 0.45, 0.8)
    scene.world = world
    scene.render.engine = "CYCLES"
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.render.resolution_percentage = 100
    cycles = scene.cycles
    cycles.samples = samples
    cycles.use_denoising = False
    cycles.max_bounces = cycles.volume_bounces = 24
    cycles.volume_biased = True
    cycles.volume_step_rate = 1.0
    scene.render.filepath = os.path.join(out_dir, f"render-{mode.replace('°', 'deg').replace(' ', '-')}.png")
    started, cpu = time.perf_counter(), _cpu_seconds()
    bpy.ops.render.render(write_still=True)
    return dict(seconds=time.perf_counter() - started, cpu_seconds=_cpu_seconds() - cpu, volumes=len(index["volumes"]),
                peak_rss=_peak_rss_bytes())


def run_worker(*args, timeout=1800):
    command = [sys.executable, os.path.abspath(__file__), "--worker", json.dumps(args)]
    done = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=timeout)
    lines = [line for line in done.stdout.splitlines() if line.startswith("{")]
    if done.returncode != 0 or not lines:
        raise RuntimeError(f"worker {args} failed:\n{done.stdout[-2000:]}\n{done.stderr[-3000:]}")
    return json.loads(lines[-1])


def mib(value):
    return f"{value / 2 ** 20:,.0f}"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--skip-render", action="store_true")
    parser.add_argument("--skip-realism", action="store_true")
    parser.add_argument("--render-size", type=int, nargs=2, default=(480, 300))
    parser.add_argument("--render-samples", type=int, default=16)
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        job = json.loads(args.worker)
        functions = {"generate": worker_generate, "bake": worker_bake, "realism": worker_realism,
                     "render": worker_render}
        print(json.dumps(functions[job[0]](*job[1:])))
        return 0
    from bench.clouds import machine_description
    print("# Cloud field benchmark")
    print(f"# machine: {machine_description()}; load average at start {os.getloadavg()[0]:.1f}")
    print(f"# command: .venv/bin/python bench/cloud_field.py {' '.join(argv if argv is not None else sys.argv[1:])}")
    print()
    with tempfile.TemporaryDirectory() as folder:
        field_path = os.path.join(folder, "field.json")
        generated = run_worker("generate", 1, field_path)
        cache = os.path.join(folder, "cache")   # the clouds baked once, merged from there
        preview = run_worker("bake", field_path, os.path.join(folder, "preview"), "per-cloud", None, None, cache)
        merged = run_worker("bake", field_path, os.path.join(folder, "merged"), "merged", None, None, cache)
        sectors = run_worker("bake", field_path, os.path.join(folder, "sectors"), "merged", None, SECTOR_DEG, cache)
        print("## Scale: 20 km × 20 km cumulus, coverage 0.3, seed 1, preview camera")
        print()
        print("| step | wall s | CPU s (÷2 = 2 idle cores) | clouds | detail | peak RSS MiB |")
        print("|---|---:|---:|---:|---|---:|")
        print(f"| generate | {generated['seconds']:.1f} | {generated['cpu_seconds']:.1f} | {generated['clouds']} | "
              f"{generated['elements']:,} elements | {mib(generated['peak_rss'])} |")
        for label, r in (("bake, one VDB per cloud", preview), ("merged (clouds from the cache)", merged),
                         (f"merged per {SECTOR_DEG:g}° of azimuth (from the cache)", sectors)):
            v = r["voxel_size_m"] or {"min": 0, "median": 0, "max": 0}
            print(f"| {label} | {r['wall_seconds']:.1f} | {r['cpu_seconds']:.1f} | {r['baked']} baked, "
                  f"{r['skipped_outside_view']} outside the view, {r['skipped_beyond_far']} beyond 60 km | "
                  f"voxels {v['min']:g}–{v['max']:g} m "
                  f"(median {v['median']:g}), {r['active_voxels']:,} active, {r['volumes']} volume(s), "
                  f"{mib(r['file_bytes'])} MiB on disk | {mib(r['peak_rss_bytes'])} |")
        print(f"\nload average after the bakes: {os.getloadavg()[0]:.1f}")
        if not args.skip_render:
            width, height = args.render_size
            print()
            print(f"## One Volume per cloud against merged grids (Cycles, {width}×{height}, "
                  f"{args.render_samples} samples, 24 volume bounces, biased)")
            print()
            print("| volumes | objects | render wall s (sync + path tracing) | CPU s | peak RSS MiB | load |")
            print("|---|---:|---:|---:|---:|---:|")
            folders = {"per-cloud": "preview", "merged": "merged", f"merged per {SECTOR_DEG:g}°": "sectors"}
            for mode in (*folders, *folders):
                r = run_worker("render", os.path.join(folder, folders[mode]), mode, width, height,
                               args.render_samples)
                print(f"| {mode} | {r['volumes']} | {r['seconds']:.1f} | {r['cpu_seconds']:.1f} | "
                      f"{mib(r['peak_rss'])} | {os.getloadavg()[0]:.1f} |")
                sys.stdout.flush()
    if args.skip_realism:
        return 0
    print()
    print("## Realism (baked grids against observations)")
    print()
    print("| field | seed | clouds | coverage (asked) | D (1.30–1.40) | size exponent b (1.7 ± 0.15) | "
          "b of the sizes drawn |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    per_type = {}
    for kind in ("cumulus", "stratocumulus", "altocumulus", "cirrus"):
        for seed in args.seeds if kind == "cumulus" else args.seeds[:1]:
            r = run_worker("realism", seed, kind)
            b = f"{r['size_exponent']:.2f} ± {r['size_exponent_se']:.2f}" if "size_exponent_drawn" in r else "—"
            d = (f"{r['fractal_dimension']:.3f} ± {r['fractal_dimension_se']:.3f}"
                 if r["fractal_dimension"] == r["fractal_dimension"] else "—")
            drawn = f"{r['size_exponent_drawn']:.3f}" if "size_exponent_drawn" in r else "—"
            print(f"| {kind} | {seed} | {r['clouds']} | {r['coverage']:.3f} ({r['coverage_asked']}) | {d} | {b} | "
                  f"{drawn} |")
            sys.stdout.flush()
            for name, t in r["types"].items():
                per_type.setdefault(name, t)
    print()
    print("| type | clouds | σt quartiles km⁻¹ | τ median (range over clouds) | thickness m | "
          "depth/width | base flatness (voxels) |")
    print("|---|---:|---|---|---|---|---:|")
    for name, t in per_type.items():
        q = ", ".join(f"{v:.1f}" for v in t["sigma_t_per_km_quartiles"])
        tau = f"{t['tau_median']:.2f} ({t['tau_median_range'][0]:.2f}–{t['tau_median_range'][1]:.2f})"
        thick = f"{t['thickness_m_range'][0]:.0f}–{t['thickness_m_range'][1]:.0f}"
        ratio = f"{t['depth_to_width_range'][0]:.2f}–{t['depth_to_width_range'][1]:.2f}"
        flat = "—" if t["base_flatness_voxels_median"] is None else f"{t['base_flatness_voxels_median']:.2f}"
        print(f"| {name} | {t['clouds']} | {q} | {tau} | {thick} | {ratio} | {flat} |")
    print(f"\nload average at the end: {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
