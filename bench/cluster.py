"""Distributed rendering benchmark: frames per hour, serial against a local Ray cluster.

    .venv/bin/python bench/cluster.py                    # 6 frames at 240x150 (about 5 minutes on 2 cores)
    .venv/bin/python bench/cluster.py --frames 4 --width 160 --height 100
    .venv/bin/python bench/cluster.py --quick             # 2 frames at 32x20, 1 sample: does it run

Every configuration renders the same sun sweep of the default scene (clouds included) from a
cold bake cache, in its own process, as a user would run it:

* ``serial``: ``python -m skyaddon render --frames ...`` (Cycles on every core);
* ``ray 1x2``: ``--cluster local --workers 1 --threads-per-worker 2`` (same cores as serial);
* ``ray 1x1`` and ``ray 2x1``: one and two workers of one thread each.

Printed per configuration: the wall time of the whole command, frames per hour, the Ray start
(``cluster.startup_s`` of the report) and, per frame, the coordination overhead: the driver's
wall time for the frame's task (submit to written) minus its wait for a free worker and the
bakes (``queued``) and minus the pipeline stages inside it, split
into loading the add-on in a fresh worker process, installing the shared bakes, and the rest
(scheduling, object transfer, the driver's checked atomic write).  The job overhead against
serial is ``(wall(ray 1x2) - wall(serial)) / frames``.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _run(args, folder, name):
    env = dict(os.environ, BLENDER_USER_RESOURCES=os.path.join(folder, f"blender-{name}"))
    out = os.path.join(folder, name)
    started = time.perf_counter()
    result = subprocess.run([sys.executable, *args, "--out", out], cwd=REPO, env=env, capture_output=True,
                            text=True)
    wall = time.perf_counter() - started
    if result.returncode != 0:
        raise SystemExit(f"{name} failed ({result.returncode}):\n{result.stderr[-3000:]}")
    with open(os.path.join(out, "skyline-sunset.json"), encoding="utf-8") as handle:
        return wall, json.load(handle)


def _mean(values):
    values = list(values)
    return sum(values) / len(values) if values else 0.0


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=6)
    parser.add_argument("--width", type=int, default=240)
    parser.add_argument("--height", type=int, default=150)
    parser.add_argument("--samples", type=int, default=8)
    parser.add_argument("--quick", action="store_true",
                        help="2 frames at 32x20, 1 sample: checks that every configuration runs (no figure)")
    args = parser.parse_args(argv)
    if args.quick:
        args.frames, args.width, args.height, args.samples = 2, 32, 20, 1
    frames = f"12:2:{args.frames}"
    common = ["render", "--scene", "skyline-sunset", "--width", str(args.width), "--height", str(args.height),
              "--samples", str(args.samples), "--frames", frames]
    configurations = [
        ("serial", ["-m", "skyaddon", *common]),
        ("ray 1x2", ["-m", "skyaddon", *common, "--cluster", "local", "--workers", "1",
                     "--threads-per-worker", "2"]),
        ("ray 1x1", ["-m", "skyaddon", *common, "--cluster", "local", "--workers", "1"]),
        ("ray 2x1", ["-m", "skyaddon", *common, "--cluster", "local", "--workers", "2"]),
    ]
    print(f"load before: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f}; "
          f"{os.cpu_count()} cores; {args.frames} frames {args.width}x{args.height}, {args.samples} samples, "
          f"skyline-sunset with clouds, cold caches")
    rows = {}
    with tempfile.TemporaryDirectory(prefix="skyaddon-bench-cluster-") as folder:
        for name, command in configurations:
            wall, report = _run(command, folder, name.replace(" ", "_"))
            rows[name] = (wall, report)
            print(f"  {name}: {wall:.1f} s", flush=True)
    serial_wall = rows["serial"][0]
    print()
    print("| configuration | wall s | frames/hour | vs serial | Ray start s | per-frame overhead s "
          "(load add-on / install bakes / rest) | render s per frame |")
    print("|---|---:|---:|---:|---:|---|---:|")
    for name, (wall, report) in rows.items():
        done = [f for f in report["frames"] if f.get("status", "done") == "done"]
        render = _mean(f["timings_s"]["render"] for f in done)
        if name == "serial":
            print(f"| {name} | {wall:.1f} | {3600 * len(done) / wall:.0f} | 1.00 | – | – | {render:.2f} |")
            continue
        timings = [f["cluster_timings_s"] for f in done]
        overhead = _mean(t["overhead"] for t in timings)
        load = _mean(t["load_addon"] for t in timings)
        install = _mean(t["install_bakes"] for t in timings)
        print(f"| {name} | {wall:.1f} | {3600 * len(done) / wall:.0f} | {serial_wall / wall:.2f} | "
              f"{report['cluster']['startup_s']:.1f} | {overhead:.2f} ({load:.2f} / {install:.3f} / "
              f"{overhead - load - install:.2f}) | {render:.2f} |")
    one, two = rows["ray 1x1"][0], rows["ray 2x1"][0]
    same_cores = rows["ray 1x2"][0]
    print()
    print(f"2 workers against 1 (one thread each): {one / two:.2f}x the frames per hour; "
          f"against 1 worker of 2 threads: {same_cores / two:.2f}x")
    print(f"job overhead against serial (ray 1x2, same cores): {(same_cores - serial_wall) / args.frames:.2f} s "
          f"per frame, of which Ray start {rows['ray 1x2'][1]['cluster']['startup_s'] / args.frames:.2f} s")
    print(f"load after: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f}")


if __name__ == "__main__":
    main()
