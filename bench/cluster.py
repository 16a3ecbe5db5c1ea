"""Distributed rendering benchmark: frames per hour, serial against a local Ray cluster.

    .venv/bin/python bench/cluster.py                    # 6 frames at 240x150 (about 5 minutes on 2 cores)
    .venv/bin/python bench/cluster.py --frames 4 --width 160 --height 100
    .venv/bin/python bench/cluster.py --quick             # 2 frames at 32x20, 1 sample: does it run

Every configuration renders the same sun sweep of the default scene (clouds included) from a
cold bake cache, in its own process, as a user would run it:

* ``serial``: ``python -m skyaddon render --frames ...`` (Cycles on every core);
* ``ray 1x2``: ``--cluster local --workers 1 --threads-per-worker 2`` (same cores as serial);
* ``ray 1x1`` and ``ray 2x1``: one and two workers of one thread each.

Printed per configuration: the 1-minute load average before and after it, the wall time of the
whole command, frames per hour, the CPU seconds per frame of every process it started (user +
system, Ray's and its workers' included, sampled from ``/proc``: a cost the other users' load
hardly inflates), the Ray start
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
import threading
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


class _CpuMeter:
    """CPU seconds (user + system) of every process whose environment holds ``marker``: the
    command, Ray's processes and its worker processes (they inherit the environment), sampled
    from ``/proc`` every ``period_s`` (a process's last ``period_s`` before it exits is lost)."""

    def __init__(self, marker, period_s=0.25):
        self.marker = marker.encode()
        self.period_s = period_s
        self.seen = {}               # (pid, start time) -> CPU seconds at its last sample
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)

    def _sample(self):
        tick = os.sysconf("SC_CLK_TCK")
        for name in os.listdir("/proc"):
            if not name.isdigit():
                continue
            try:
                with open(f"/proc/{name}/environ", "rb") as handle:
                    if self.marker not in handle.read():
                        continue
                with open(f"/proc/{name}/stat", "rb") as handle:
                    fields = handle.read().rsplit(b")", 1)[1].split()
            except OSError:
                continue
            # stat fields after the command: utime 14, stime 15, starttime 22 (1-based, man 5 proc)
            self.seen[(int(name), int(fields[19]))] = (int(fields[11]) + int(fields[12])) / tick

    def _loop(self):
        while not self._stop.is_set():
            self._sample()
            self._stop.wait(self.period_s)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()

    def seconds(self):
        return sum(self.seen.values())


def _run(args, folder, name):
    """(wall s, CPU s, 1-minute load before and after, report) of one configuration."""
    env = dict(os.environ, BLENDER_USER_RESOURCES=os.path.join(folder, f"blender-{name}"))
    out = os.path.join(folder, name)
    load_before = os.getloadavg()[0]
    with _CpuMeter(env["BLENDER_USER_RESOURCES"]) as meter:
        started = time.perf_counter()
        result = subprocess.run([sys.executable, *args, "--out", out], cwd=REPO, env=env, capture_output=True,
                                text=True)
        wall = time.perf_counter() - started
    cpu = meter.seconds()
    if result.returncode != 0:
        raise SystemExit(f"{name} failed ({result.returncode}):\n{result.stderr[-3000:]}")
    with open(os.path.join(out, "skyline-sunset.json"), encoding="utf-8") as handle:
        return wall, cpu, (load_before, os.getloadavg()[0]), json.load(handle)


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
            rows[name] = _run(command, folder, name.replace(" ", "_"))
            wall, cpu, loads, _report = rows[name]
            print(f"  {name}: {wall:.1f} s, {cpu:.1f} CPU s, load {loads[0]:.1f} -> {loads[1]:.1f}", flush=True)
    serial_wall = rows["serial"][0]
    print()
    print("| configuration | load before → after | wall s | frames/hour | vs serial | CPU s per frame | Ray start s "
          "| per-frame overhead s (load add-on / install bakes / rest) | render s per frame |")
    print("|---|---|---:|---:|---:|---:|---:|---|---:|")
    for name, (wall, cpu, loads, report) in rows.items():
        done = [f for f in report["frames"] if f.get("status", "done") == "done"]
        render = _mean(f["timings_s"]["render"] for f in done)
        head = (f"| {name} | {loads[0]:.1f} → {loads[1]:.1f} | {wall:.1f} | {3600 * len(done) / wall:.0f} | "
                f"{serial_wall / wall:.2f} | {cpu / len(done):.1f} |")
        if name == "serial":
            print(f"{head} – | – | {render:.2f} |")
            continue
        timings = [f["cluster_timings_s"] for f in done]
        overhead = _mean(t["overhead"] for t in timings)
        load = _mean(t["load_addon"] for t in timings)
        install = _mean(t["install_bakes"] for t in timings)
        print(f"{head} {report['cluster']['startup_s']:.1f} | {overhead:.2f} ({load:.2f} / {install:.3f} / "
              f"{overhead - load - install:.2f}) | {render:.2f} |")
    one, two = rows["ray 1x1"][0], rows["ray 2x1"][0]
    same_cores = rows["ray 1x2"][0]
    print()
    print(f"2 workers against 1 (one thread each): {one / two:.2f}x the frames per hour; "
          f"against 1 worker of 2 threads: {same_cores / two:.2f}x")
    print(f"job overhead against serial (ray 1x2, same cores): {(same_cores - serial_wall) / args.frames:.2f} s "
          f"per frame, of which Ray start {rows['ray 1x2'][3]['cluster']['startup_s'] / args.frames:.2f} s")
    print(f"load after: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f}")


if __name__ == "__main__":
    main()
