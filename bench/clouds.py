"""Cloud kernel benchmark: C vs NumPy vs Blender Geometry Nodes, 128³ / 256³ / 512³ domains.

    .venv/bin/python bench/clouds.py                     # all sizes (about 2–3 minutes)
    .venv/bin/python bench/clouds.py --sizes 128 256     # quicker

For each domain size N the voxel size is chosen so the preset's domain (union of its
elements' bounds plus the warp margin) is N voxels along its longest axis.  Every
measurement runs in its own subprocess so its peak resident memory (ru_maxrss) is its
own.  Reported per size:

* C: the whole ``bake_cloud`` (culling, evaluation on 2 threads, VDB copy, prune, write);
* NumPy: the whole bake up to ``--numpy-full-max`` (default 256), above it the NumPy
  evaluation of an evenly strided sample of bricks (the rate is per evaluated voxel);
* Geometry Nodes (through bpy, same run): a Volume Cube node over the same box at the
  same resolution, its Density driven by a 6-octave Noise Texture (Detail 5) of the
  position, timed by evaluating the depsgraph.  It is dense (every voxel of the box) and
  has no warp, metaballs or Worley noise, so it does less per voxel than the cloud kernel;
  up to ``--gn-max`` (default 256; 512³ takes minutes).

Rates: "domain Mvox/s" = voxels of the domain box / seconds (what a dense evaluator must
cover); "evaluated Mvox/s" = voxels in kept bricks / seconds.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO not in sys.path:  # a script in bench/, run as `python bench/clouds.py` (not the add-on)
    sys.path.insert(0, REPO)


def _peak_rss_bytes() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def _description(preset):
    from kernels.clouds import load_cloud_preset
    return load_cloud_preset(preset).placed(center_m=(0.0, 0.0, 1500.0), size_m=800.0)


def _voxel_for(description, n):
    import numpy as np
    margin = description.noise.warp_amplitude_m
    positives = [e for e in description.elements if not e.negative]
    lo = np.min([e.world_bounds_m(margin)[0] for e in positives], axis=0)
    hi = np.max([e.world_bounds_m(margin)[1] for e in positives], axis=0)
    return float((hi - lo).max() / n)


def worker_bake(preset, n, backend):
    from kernels.clouds import bake_cloud, bricks
    from kernels.openvdb_module import get_openvdb
    get_openvdb()  # loading the module is start-up cost, not bake time
    description = _description(preset)
    voxel = _voxel_for(description, n)
    baseline = _peak_rss_bytes()
    with tempfile.TemporaryDirectory() as folder:
        started = time.perf_counter()
        result = bake_cloud(description, voxel_size_m=voxel, seed=1, backend=backend,
                            out_path=os.path.join(folder, "cloud.vdb"),
                            memory_limit_bytes=16 * 2 ** 30)
        seconds = time.perf_counter() - started
    layout = bricks.plan_bricks(description, voxel, description.noise.warp_amplitude_m, 2 ** 40)
    dims = (layout.domain_max_index - layout.domain_min_index + 1).tolist()
    return dict(seconds=seconds, voxel_m=voxel, dims=dims, domain=result.voxel_count,
                evaluated=result.evaluated_voxel_count, active=result.active_voxel_count,
                file_bytes=result.file_bytes, peak_rss=_peak_rss_bytes(), baseline_rss=baseline,
                sampled=False)


def worker_numpy_sample(preset, n, bricks_wanted):
    import numpy as np
    from kernels.clouds import bricks, evaluate
    description = _description(preset)
    voxel = _voxel_for(description, n)
    layout = bricks.plan_bricks(description, voxel, description.noise.warp_amplitude_m, 2 ** 40)
    step = max(1, layout.brick_count // bricks_wanted)
    pick = np.arange(0, layout.brick_count, step)
    sample = bricks.sub_layout(layout, pick)
    started = time.perf_counter()
    for _ in evaluate.iter_chunks(description, sample, voxel, 1, "numpy"):
        pass
    seconds = time.perf_counter() - started
    # Scale the sample's time to the whole layout (same bricks, evenly strided).
    full_seconds = seconds * layout.brick_count / len(pick)
    dims = (layout.domain_max_index - layout.domain_min_index + 1).tolist()
    return dict(seconds=full_seconds, voxel_m=voxel, dims=dims, domain=layout.domain_voxels,
                evaluated=layout.brick_count * 512, active=None, file_bytes=None,
                peak_rss=_peak_rss_bytes(), baseline_rss=None, sampled=True,
                sample_bricks=int(len(pick)))


def worker_geometry_nodes(dims, octaves):
    """Blender's own comparable job: Volume Cube of a Noise Texture, dense, same resolution."""
    os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="bench-clouds-"))
    import bpy
    bpy.ops.wm.read_homefile(use_empty=True)
    tree = bpy.data.node_groups.new("bench_cloud", "GeometryNodeTree")
    tree.interface.new_socket(name="Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    output = tree.nodes.new("NodeGroupOutput")
    cube = tree.nodes.new("GeometryNodeVolumeCube")
    noise = tree.nodes.new("ShaderNodeTexNoise")
    position = tree.nodes.new("GeometryNodeInputPosition")
    tree.links.new(position.outputs["Position"], noise.inputs["Vector"])
    tree.links.new(noise.outputs["Fac"], cube.inputs["Density"])
    tree.links.new(cube.outputs[0], output.inputs[0])
    for axis, count in zip("XYZ", dims):
        cube.inputs[f"Resolution {axis}"].default_value = int(count)
    noise.inputs["Detail"].default_value = float(octaves - 1)  # Detail d sums d + 1 octaves
    noise.inputs["Scale"].default_value = 5.0
    mesh = bpy.data.meshes.new("bench_cloud")
    obj = bpy.data.objects.new("bench_cloud", mesh)
    bpy.context.scene.collection.objects.link(obj)
    obj.modifiers.new("cloud", "NODES").node_group = tree
    baseline = _peak_rss_bytes()
    started = time.perf_counter()
    depsgraph = bpy.context.evaluated_depsgraph_get()
    evaluated = obj.evaluated_get(depsgraph)
    geometry = evaluated.evaluated_geometry()
    seconds = time.perf_counter() - started
    assert geometry.volume is not None, "Volume Cube produced no volume"
    voxels = int(dims[0]) * int(dims[1]) * int(dims[2])
    return dict(seconds=seconds, domain=voxels, evaluated=voxels, peak_rss=_peak_rss_bytes(),
                baseline_rss=baseline)


def run_worker(*args, timeout=900):
    command = [sys.executable, os.path.abspath(__file__), "--worker", json.dumps(args)]
    done = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=timeout)
    lines = [line for line in done.stdout.splitlines() if line.startswith("{")]
    if done.returncode != 0 or not lines:
        raise RuntimeError(f"worker {args} failed:\n{done.stdout}\n{done.stderr[-3000:]}")
    return json.loads(lines[-1])


def machine_description() -> str:
    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as handle:
            for line in handle:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    memory = ""
    try:
        with open("/proc/meminfo") as handle:
            kib = int(handle.readline().split()[1])
            memory = f", {kib / 2 ** 20:.0f} GiB RAM"
    except (OSError, ValueError, IndexError):
        pass
    return f"{model}, {os.cpu_count()} cores{memory}, Python {platform.python_version()}"


def mib(value, digits=0):
    return "—" if value is None else f"{value / 2 ** 20:,.{digits}f}"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[128, 256, 512])
    parser.add_argument("--preset", default="cumulus-humilis")
    parser.add_argument("--numpy-full-max", type=int, default=256)
    parser.add_argument("--numpy-sample-bricks", type=int, default=1500)
    parser.add_argument("--gn-max", type=int, default=256)
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        job = json.loads(args.worker)
        kind, rest = job[0], job[1:]
        result = {"bake": worker_bake, "numpy_sample": worker_numpy_sample,
                  "gn": worker_geometry_nodes}[kind](*rest)
        print(json.dumps(result))
        return 0

    from kernels.clouds import load_cloud_preset
    octaves = load_cloud_preset(args.preset).noise.octaves
    print(f"# Cloud bake benchmark — preset {args.preset} at 800 m, {octaves} fBm octaves, seed 1")
    print(f"# machine: {machine_description()}")
    print(f"# command: .venv/bin/python bench/clouds.py --sizes {' '.join(map(str, args.sizes))}")
    print()
    print("| domain | voxel | path | seconds | domain Mvox/s | evaluated Mvox/s | active | "
          "peak RSS MiB | VDB MiB | vs C |")
    print("|---|---|---|---:|---:|---:|---:|---:|---:|---:|")
    for n in args.sizes:
        c = run_worker("bake", args.preset, n, "c")
        if n <= args.numpy_full_max:
            numpy_run = run_worker("bake", args.preset, n, "numpy")
        else:
            numpy_run = run_worker("numpy_sample", args.preset, n, args.numpy_sample_bricks)
        rows = [("C (2 threads)", c), ("NumPy" + (" (sampled)" if numpy_run["sampled"] else ""), numpy_run)]
        if n <= args.gn_max:
            rows.append(("Geometry Nodes", run_worker("gn", c["dims"], octaves)))
        dims = "×".join(str(d) for d in c["dims"])
        for label, run in rows:
            active = run.get("active")
            active_text = "—" if active is None else f"{100.0 * active / run['domain']:.1f}%"
            print(f"| {dims} | {c['voxel_m']:.2f} m | {label} | {run['seconds']:.2f} | "
                  f"{run['domain'] / run['seconds'] / 1e6:.2f} | {run['evaluated'] / run['seconds'] / 1e6:.2f} | "
                  f"{active_text} | {mib(run['peak_rss'])} | {mib(run.get('file_bytes'), 1)} | "
                  f"{run['seconds'] / c['seconds']:.1f}× |")
        sys.stdout.flush()
    print()
    print("'vs C' = that path's seconds / the C bake's seconds at the same domain (higher = C faster).")
    print("Peak RSS includes the interpreter and NumPy (~60 MiB; bpy for Geometry Nodes).")
    return 0


if __name__ == "__main__":
    sys.exit(main())
