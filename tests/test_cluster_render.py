"""A real Ray cluster with 2 worker processes renders a sun sweep that reaches the night.

One Ray head for the whole module (``ray start --head``, 2 CPUs, token authentication, loopback
only), which the cluster runs join; every command line runs in its own process as a user runs
it, each with a fresh Blender user folder (so its bake cache starts empty), and the head's
worker processes with one of their own, as if on another machine:

1. the serial reference: ``python -m skyaddon render --frames 60,59,58,57,-19 --sky-tolerance
   0.1`` (32×20, 2 samples, a 32×16 sky, four tiny clouds): the time-lapse plan bakes three key
   skies, interpolates one frame between two of them and bakes nothing for the night frame,
   which keeps the exposure of the lit frame before it; its bakes go to a ``--cache`` folder, and
   the assembled scene is saved (``--save-blend``);
2. the same request on the cluster while this test kills worker processes with SIGKILL in the
   middle of their frames: the interpolated frame's worker once (Ray re-runs it on another
   worker and it completes), the night frame's worker on both of its attempts (it is reported
   failed with its error while the others complete; exit status 1);
3. ``--resume``: only the night frame is rendered, with the same plan (its keys found in the
   cache, no bake task) and so the exposure of the lit frame before it;
4. ``--resume`` again: nothing is rendered, no cluster starts, no file is touched;
5. as soon as the serial run has saved it, beside 2 and 3 on the same head: the saved .blend
   (``--blend``) with tolerance 0 for a lit frame and a night frame, one task at a time
   (``--threads-per-worker 2``), each worker process replaced after 2 tasks
   (``--tasks-per-worker``), its bakes in a ``--cache`` folder that the workers read and write.

Cycles' sampling pattern depends only on the pixel, the sample and the seed, and each worker
renders with one thread, so a frame rendered on any worker must equal the serial frame bit
for bit (noise bound: zero); the sky plan is the serial run's, so the interpolated and the night
frames must too.  Which process rendered what is read from the report and checked against the
processes that were killed.
"""
import contextlib
import io
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time

import numpy as np
import pytest

pytestmark = [pytest.mark.blender, pytest.mark.render]

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY = ["--scene", "skyline-sunset", "--width", "32", "--height", "20", "--samples", "2",
        "--sky-texture-width", "32", "--voxel-size", "80"]
SWEEP = [*TINY, "--sky-tolerance", "0.1", "--frames", "60,59,58,57,-19"]   # above the floor of a whole sky
KINDS = ["bake", "interpolate", "bake", "bake", "night"]
NAMES = [f"skyline-sunset_f{i:03d}" for i in range(len(KINDS))]
RENDER = ["-m", "skyaddon", "render"]
# The saved scene: a lit frame, then the night; without aerial perspective (the sweep has it on).
BLEND = ["--frames", "10,-19", "--sky-tolerance", "0", "--aerial-perspective", "off"]
BLEND_NAMES = ["scene_f000", "scene_f001"]
TASK_TITLE = "ray::skyaddon "
# (frame, how many of its attempts to kill): the interpolated frame survives one kill, the night fails twice.
KILLS = {NAMES[1]: 1, NAMES[4]: 2}
FAILED = 4
# The report's sky entry of a frame, as far as it says what the frame shows (not where files lie).
SKY_FIELDS = ("kind", "bakes", "rebaked", "interpolation_t", "predicted_reuse_error", "reuse_budget",
              "verified_ratio", "sky_tolerance", "sky_settings", "night", "rotation_z_rad", "sun",
              "mean_luminance_cd_m2", "exposure_ev", "inputs", "hash", "reused_cache")


def _env(root, name):
    env = dict(os.environ)
    env["BLENDER_USER_RESOURCES"] = str(root / f"blender-{name}")
    return env


def _descendants(pid):
    """The processes below ``pid``, from the kernel's list of each thread's children."""
    found, frontier = set(), [pid]
    while frontier:
        parent = frontier.pop()
        try:
            threads = os.listdir(f"/proc/{parent}/task")
        except OSError:
            continue
        for thread in threads:
            try:
                with open(f"/proc/{parent}/task/{thread}/children") as handle:
                    children = {int(child) for child in handle.read().split()}
            except (OSError, ValueError):
                continue
            frontier.extend(children - found)
            found |= children
    return found


def _title(pid):
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as handle:
            return handle.read().split(b"\0")[0].decode(errors="replace")
    except OSError:
        return ""


def _staging(pid):
    """Whether worker ``pid`` holds a frame's private staging folder now."""
    prefix = f"skyaddon-frame-{pid}-"
    return any(name.startswith(prefix) for name in os.listdir(tempfile.gettempdir()))


def _run_killing(args, env, kills, workers_of, timeout=480, meanwhile=lambda: None):
    """Run ``args``; SIGKILL each worker process (a descendant of ``workers_of``) that runs a frame
    of ``kills``, 0.2 s after the frame's private staging folder appeared (so the task is past
    recording its start and in the middle of its work, however loaded the machine).
    ``meanwhile()`` is called every 50 ms until the kills are done."""
    process = _start(args, env)
    remaining = dict(kills)
    seen, killed = {}, []
    deadline = time.monotonic() + timeout
    while process.poll() is None and any(remaining.values()) and time.monotonic() < deadline:
        meanwhile()
        now = time.monotonic()
        for pid in _descendants(workers_of):
            title = _title(pid)
            if not title.startswith(TASK_TITLE):
                continue
            frame = title[len(TASK_TITLE):].strip()
            if remaining.get(frame) and (pid, frame) not in {(p, f) for p, f in killed}:
                if not _staging(pid):
                    continue
                first = seen.setdefault((pid, frame), now)
                if now - first >= 0.2:
                    os.kill(pid, signal.SIGKILL)
                    killed.append((pid, frame))
                    remaining[frame] -= 1
        time.sleep(0.05)
    return _finish(process, timeout=max(1.0, deadline - time.monotonic())), killed


def _report(run, out, name="skyline-sunset"):
    path = out / f"{name}.json"
    assert path.is_file(), f"no report (exit {run.returncode}):\n{run.stderr[-3000:]}"
    with open(path, encoding="utf-8") as handle:
        return json.load(handle)


def _start(args, env):
    return subprocess.Popen([sys.executable, *RENDER, *map(str, args)], cwd=REPO_ROOT, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def _finish(process, timeout=480):
    # Generous: each fresh worker computes the sky's multiple-scattering tables unless another has
    # written them to the cache already, and the machine may be shared.
    out, err = process.communicate(timeout=timeout)
    return subprocess.CompletedProcess(process.args, process.returncode, out, err)


def _run(args, env):
    return _finish(_start(args, env))


def _in_process(args):
    """The command line run by this process's add-on (nothing to render: no Blender start to pay for)."""
    from addon_helpers import enable_addon
    errors = io.StringIO()
    with contextlib.redirect_stderr(errors):
        status = enable_addon().skyaddon.cli.main(["render", *map(str, args)])
    return subprocess.CompletedProcess(args, status, "", errors.getvalue())


def _free_port():
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


# Kills the head's process group (Ray's GCS, raylet and agents) if the test process dies
# without stopping it (killed by a timeout, say); exits once the head is gone.
WATCHDOG = """
import os, shutil, signal, sys, time
group, parent, temp = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
while os.getppid() == parent:
    time.sleep(0.5)
    try:
        os.killpg(group, 0)
    except ProcessLookupError:
        sys.exit(0)
try:
    os.killpg(group, signal.SIGKILL)
except ProcessLookupError:
    pass
shutil.rmtree(temp, ignore_errors=True)
"""


class _Head:
    """``ray start --head --block`` on the loopback address, in its own process group, with a
    watchdog (in a session of its own) that kills the group if this process dies first."""

    def __init__(self, env):
        self.port = _free_port()
        self.temp = tempfile.mkdtemp(prefix="skyray-", dir="/tmp")   # short: Unix socket paths
        ray = os.path.join(os.path.dirname(sys.executable), "ray")
        self.process = subprocess.Popen(
            [ray, "start", "--head", "--block", "--node-ip-address", "127.0.0.1", "--port", str(self.port),
             "--num-cpus", "2", "--include-dashboard", "false", "--disable-usage-stats", "--temp-dir", self.temp],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        self.watchdog = subprocess.Popen(
            [sys.executable, "-c", WATCHDOG, str(self.process.pid), str(os.getpid()), self.temp],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        self.address = f"127.0.0.1:{self.port}"

    def wait_ready(self, timeout=120):
        """Until the head's raylet listens (its socket exists)."""
        deadline = time.monotonic() + timeout
        socket_path = os.path.join(self.temp, "session_latest", "sockets", "raylet")
        while not os.path.exists(socket_path):
            assert self.process.poll() is None, "ray start exited"
            assert time.monotonic() < deadline, "the Ray head did not start"
            time.sleep(0.1)

    def terminate(self):
        """Ask the head to shut down (it takes a few seconds; :meth:`stop` waits for it)."""
        try:
            os.killpg(self.process.pid, signal.SIGTERM)
        except ProcessLookupError:
            pass

    def stop(self):
        self.terminate()
        try:
            self.process.wait(timeout=2)
        except subprocess.TimeoutExpired:
            pass
        try:
            os.killpg(self.process.pid, signal.SIGKILL)   # what SIGTERM left of the group
        except ProcessLookupError:
            pass
        self.process.wait(timeout=10)
        self.watchdog.wait(timeout=10)        # it sees the group gone within 0.5 s
        shutil.rmtree(self.temp, ignore_errors=True)


@pytest.fixture(scope="module")
def runs(tmp_path_factory, request):
    root = tmp_path_factory.mktemp("cluster")
    token = {"RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": secrets.token_hex(32)}
    # The drivers and the head's workers have Blender user folders (bake caches) of their own,
    # as on different machines: a bake reaches the other side only through the object store.
    joined = dict(_env(root, "cluster"), **token)
    out = root / "cluster"
    head = _Head(dict(_env(root, "workers"), **token))      # starts while the serial run renders
    request.addfinalizer(head.stop)
    try:
        serial_process = _start([*SWEEP, "--out", root / "serial", "--cache", root / "serial-cache",
                                 "--save-blend", root / "scene.blend"], _env(root, "serial"))
        blend = []

        def start_blend_once_saved():
            # The saved scene's job joins the head as soon as the serial run has written it.
            if not blend and serial_process.poll() is not None:
                blend.append(_start([*BLEND, "--blend", root / "scene.blend", "--out", root / "blend-cluster",
                                     "--cache", root / "blend-cache", "--cluster", head.address,
                                     "--threads-per-worker", "2", "--tasks-per-worker", "2"], joined))

        head.wait_ready()
        killed_run, killed = _run_killing([*SWEEP, "--cluster", head.address, "--out", out], joined, KILLS,
                                          head.process.pid, meanwhile=start_blend_once_saved)
        serial = _finish(serial_process)
        start_blend_once_saved()
        snapshot = {name: (out / f"{name}.exr").stat() for name in NAMES if (out / f"{name}.exr").exists()}
        first_report = _report(killed_run, out)
        resumed = _run([*SWEEP, "--cluster", head.address, "--out", out, "--resume"], joined)
        blend_cluster = _finish(blend[0])
    finally:
        head.terminate()      # shuts down while the rest runs
    resumed_report = _report(resumed, out)
    after_resume = {name: (out / f"{name}.exr").stat() for name in NAMES}
    again = _in_process([*SWEEP, "--cluster", "local", "--out", out, "--resume"])
    return {"root": root, "serial": serial, "killed_run": killed_run, "killed": killed, "snapshot": snapshot,
            "first_report": first_report, "resumed": resumed, "resumed_report": resumed_report,
            "after_resume": after_resume, "again": again, "head": head.address,
            "blend_cluster": blend_cluster}


def _oiio():
    import bpy
    bpy.utils.expose_bundled_modules()
    import OpenImageIO
    return OpenImageIO


def _pixels(path):
    image = _oiio().ImageInput.open(str(path))
    assert image is not None, path
    try:
        return np.asarray(image.read_image("float"))
    finally:
        image.close()


def _ok(run):
    assert run.returncode == 0, f"exit {run.returncode}:\n{run.stderr[-3000:]}"


def _serial_report(runs, folder="serial", name="skyline-sunset"):
    _ok(runs["serial"])
    with open(runs["root"] / folder / f"{name}.json", encoding="utf-8") as handle:
        return json.load(handle)


def _cached(folder, kind, suffix):
    return sorted(p.name for p in (folder / kind).iterdir() if p.name.endswith(suffix))


def _key_bakes(user_folder):
    """The sky bakes in a Blender user folder's add-on cache (not a frame's interpolated sky)."""
    return sorted(p.name for p in user_folder.rglob("sky-*.exr") if "time-lapse-frame" not in p.name)


def test_killed_workers_are_retried_elsewhere_and_a_frame_failing_twice_is_reported(runs):
    run, report = runs["killed_run"], runs["first_report"]
    assert sorted(f for _p, f in runs["killed"]) == [NAMES[1], NAMES[FAILED], NAMES[FAILED]], runs["killed"]
    assert run.returncode == 1, run.stderr[-3000:]
    frames = {f["name"]: f for f in report["frames"]}
    assert [frames[n]["status"] for n in NAMES] == ["done", "done", "done", "done", "failed"]
    assert "died 2 times" in frames[NAMES[FAILED]]["error"]
    assert f"skyaddon: error: frame {NAMES[FAILED]}:" in run.stderr
    assert report["cluster"]["frames_failed"] == 1 and report["cluster"]["frames_rendered"] == 4
    killed_pids = {pid for pid, _f in runs["killed"]}
    # The interpolated frame started twice: first on the process that was killed, then on another one.
    attempts = [a["worker"]["pid"] for a in frames[NAMES[1]]["attempts"]]
    assert len(attempts) == 2 and attempts[0] in killed_pids and attempts[1] != attempts[0]
    assert frames[NAMES[1]]["worker"]["pid"] == attempts[1]
    assert {a["worker"]["pid"] for a in frames[NAMES[FAILED]]["attempts"]} <= killed_pids
    # No partial file: only the finished frames' images and the report are in --out, and the
    # killed workers' private staging folders were removed by the tasks that ran after them.
    out = runs["root"] / "cluster"
    finished = [n for n in NAMES if n != NAMES[FAILED]]
    expected = {f"{n}.{kind}" for n in finished for kind in ("png", "exr")} | {"skyline-sunset.json"}
    assert set(runs["snapshot"]) == set(finished)
    assert {p.name for p in out.iterdir()} >= expected
    leftovers = [name for name in os.listdir(tempfile.gettempdir())
                 if any(name.startswith(f"skyaddon-frame-{pid}-") for pid in killed_pids)]
    assert leftovers == []


def test_one_progress_line_per_finished_frame_with_an_eta(runs):
    lines = [line for line in runs["killed_run"].stderr.splitlines() if line.startswith("skyaddon: [")]
    assert len(lines) == len(NAMES)
    for count, line in enumerate(lines, start=1):
        assert line.startswith(f"skyaddon: [{count}/{len(NAMES)}] frame skyline-sunset_f00") and "ETA" in line
    assert sum("FAILED" in line for line in lines) == 1


def _assert_same_pixels(serial_folder, cluster_folder, names):
    for name in names:
        for kind in ("exr", "png"):
            serial = _pixels(serial_folder / f"{name}.{kind}")
            cluster = _pixels(cluster_folder / f"{name}.{kind}")
            assert serial.shape == cluster.shape == (20, 32, 4 if kind == "exr" else 3)
            np.testing.assert_array_equal(cluster, serial, err_msg=f"{name}.{kind}")


def test_cluster_frames_equal_the_serial_frames(runs):
    """Keys, the interpolated frame, the night frame: the serial sequence's pixels, bit for bit."""
    _ok(runs["serial"])
    _ok(runs["resumed"])
    _assert_same_pixels(runs["root"] / "serial", runs["root"] / "cluster", NAMES)


def test_report_is_the_serial_report_plus_the_worker_and_its_timings(runs):
    """Per frame the serial sun, exposure and sky (which keys, interpolated or baked, re-baked or not)."""
    _ok(runs["resumed"])
    serial, first, report = _serial_report(runs), runs["first_report"], runs["resumed_report"]
    assert [f["sky"]["kind"] for f in serial["frames"]] == KINDS
    assert [f["name"] for f in report["frames"]] == NAMES
    assert set(serial) <= set(report) and report["complete"] is True
    assert dict(first["time_lapse"], bake_s=None) == dict(serial["time_lapse"], bake_s=None)
    for frame, reference in zip(report["frames"], serial["frames"]):
        assert set(reference) <= set(frame)
        for key in ("index", "time", "sun_elevation_deg", "sun_azimuth_deg", "exposure_ev"):
            assert frame[key] == reference[key], (frame["name"], key)
        for key in SKY_FIELDS:
            assert frame["sky"].get(key) == reference["sky"].get(key), (frame["name"], key)
        assert frame["status"] == "done" and len(frame["request_hash"]) == 64
        assert frame["worker"]["pid"] > 0 and frame["worker"]["host"]
        assert os.path.basename(frame["outputs"]["exr"]) == f"{frame['name']}.exr"
        timings = frame["cluster_timings_s"]
        assert timings["wall"] >= timings["task"] >= timings["stages"] > frame["timings_s"]["render"] > 0
    # The resumed night frame keeps the exposure of the lit frame before it (rendered by the first
    # run): the plan carries it over.
    night, lit = report["frames"][FAILED], report["frames"][FAILED - 1]
    assert night["exposure_ev"] == lit["exposure_ev"] and lit.get("resumed") and not night.get("resumed")
    # The resume planned with the first run's keys, found in the cache: nothing baked again, no bake task.
    assert report["time_lapse"]["rebaked"] == 0
    assert [b.get("found_in_cache") for b in report["cluster"]["bakes"]] == [True] * 3
    assert report["render"]["resolution"] == serial["render"]["resolution"]
    assert report["camera"]["matrix_world"] == serial["camera"]["matrix_world"]


def test_the_serial_plans_bakes_are_made_once_each_and_fetched_by_the_frames(runs):
    serial, report = _serial_report(runs), runs["first_report"]
    keys = sorted({key for f in serial["frames"] for key in f["sky"]["bakes"]})
    assert len(keys) == serial["time_lapse"]["sky_bakes"] == 3
    bakes = report["cluster"]["bakes"]
    assert sorted(b["bake"] for b in bakes) == sorted(["clouds"] + [f"sky-{key}" for key in keys])
    for bake in bakes:
        assert bake["attempts"] == 1 and bake["worker"]["pid"] > 0     # one task, one worker
    # The workers' cache holds exactly the serial plan's bakes: no frame baked a sky of its own;
    # and the driver's cache, where nothing bakes, holds them too: installed from the bytes
    # the bake tasks returned through the object store, verified.
    serial_keys = _cached(runs["root"] / "serial-cache", "sky", ".exr")
    assert _key_bakes(runs["root"] / "blender-workers") == serial_keys
    assert _key_bakes(runs["root"] / "blender-cluster") == serial_keys
    # Four clouds: each VDB travels with its checksum (kernels.artefacts), so the other
    # workers' caches verify it before reuse.
    clouds = next(b for b in bakes if b["bake"] == "clouds")
    names = sorted(f["name"] for f in clouds["files"])
    assert len(names) == 8 and names == sorted([n for n in names if n.endswith(".vdb")] +
                                               [n + ".sha256" for n in names if n.endswith(".vdb")])
    # Every frame found the clouds in its cache (installed from the bake), none baked them.
    assert all(c["reused_cache"] for c in report["clouds"])
    assert {os.path.basename(c["path"]) for c in report["clouds"]} == {n for n in names if n.endswith(".vdb")}


def _tables_computed_by_tasks(report):
    """The multiple-scattering tables each task of a cluster report computed itself."""
    return ([(f["name"], f.get("multiple_scattering_computed")) for f in report["frames"] if f["status"] == "done"
             and not f.get("resumed")] +
            [(b["bake"], b.get("multiple_scattering_computed")) for b in report["cluster"]["bakes"]
             if not b.get("found_in_cache")])


def test_multiple_scattering_tables_are_computed_once_by_the_driver_and_fetched_by_the_workers(runs):
    """The driver computes each table the serial run computed (sky and aerial perspective: the same
    content hashes), once; the workers, whose user folder has a cache of its own, install them from
    the object store (the files are there, verified) and compute none."""
    serial, report, resumed = _serial_report(runs), runs["first_report"], runs["resumed_report"]
    root = runs["root"]
    serial_tables = _cached(root / "serial-cache", "sky-tables", ".npz")
    assert len(serial_tables) >= 1
    tables = report["cluster"]["multiple_scattering_tables"]
    assert sorted(f"ms-{t['key']}.npz" for t in tables) == serial_tables        # each once, the serial ones
    assert {use for t in tables for use in t["uses"]} == {"sky", "aerial perspective"}
    assert not any(t["found_in_cache"] for t in tables) and all(t["bytes"] > 0 for t in tables)
    computed = _tables_computed_by_tasks(report)
    assert len(computed) == 4 + 4 and all(keys == [] for _task, keys in computed), computed
    for user_folder in ("blender-workers", "blender-cluster"):
        assert sorted(p.name for p in (root / user_folder).rglob("ms-*.npz")) == serial_tables, user_folder
    # The resume finds them in the driver's cache, verified, and ships them: nothing computed anywhere.
    assert [t["found_in_cache"] for t in resumed["cluster"]["multiple_scattering_tables"]] == [True] * len(tables)
    assert [keys for _task, keys in _tables_computed_by_tasks(resumed)] == [[]]


def test_resume_renders_only_the_failed_frame_then_nothing(runs):
    _ok(runs["resumed"])
    _ok(runs["again"])
    report = runs["resumed_report"]
    assert report["cluster"]["frames_rendered"] == 1 and report["cluster"]["frames_skipped"] == len(NAMES) - 1
    assert report["cluster"]["address"] == runs["head"] and report["cluster"]["nodes"] == 1
    assert [bool(f.get("resumed")) for f in report["frames"]] == [name != NAMES[FAILED] for name in NAMES]
    for name, before in runs["snapshot"].items():
        after = runs["after_resume"][name]
        assert (after.st_ino, after.st_mtime_ns) == (before.st_ino, before.st_mtime_ns), name
    lines = [line for line in runs["resumed"].stderr.splitlines() if line.startswith("skyaddon: [")]
    assert len(lines) == 1 and NAMES[FAILED] in lines[0]
    # The second --resume renders nothing and starts no cluster.
    assert f"{len(NAMES)} of {len(NAMES)} frames are intact, skipped" in runs["again"].stderr
    assert not [line for line in runs["again"].stderr.splitlines() if line.startswith("skyaddon: [")]
    for name in NAMES:
        after = (runs["root"] / "cluster" / f"{name}.exr").stat()
        assert after.st_mtime_ns == runs["after_resume"][name].st_mtime_ns


def test_cache_folder_holds_the_bakes_by_content_hash(runs):
    """--cache DIR: the serial run and a cluster's workers read and write only there."""
    serial = _serial_report(runs)
    _ok(runs["blend_cluster"])
    root = runs["root"]
    clouds = {os.path.basename(c["path"]) for c in serial["clouds"]}
    assert len(clouds) == 4 and set(_cached(root / "serial-cache", "clouds", ".vdb")) == clouds
    assert all(os.path.dirname(c["path"]) == str(root / "serial-cache" / "clouds") for c in serial["clouds"])
    keys = {key for f in serial["frames"] for key in f["sky"]["bakes"]}
    assert _cached(root / "serial-cache", "sky", ".exr") == sorted(f"sky-{key}.exr" for key in keys)
    # The cluster run of the saved scene baked the same clouds (same content hash) and its lit
    # frame's sky into its --cache folder, not into the workers' user folder.
    report = _report(runs["blend_cluster"], root / "blend-cluster", "scene")
    sky = f"sky-{report['frames'][0]['sky']['hash']}.exr"
    assert _cached(root / "blend-cache", "clouds", ".vdb") == sorted(clouds)
    assert _cached(root / "blend-cache", "sky", ".exr") == [sky]
    assert all(os.path.dirname(c["path"]) == str(root / "blend-cache" / "clouds") for c in report["clouds"])
    assert os.path.dirname(report["frames"][0]["sky"]["image_path"]) == str(root / "blend-cache" / "sky")
    assert sky not in _key_bakes(root / "blender-workers") and sky not in _key_bakes(root / "blender-cluster")


def test_a_blend_file_reaching_the_night_one_task_at_a_time_with_workers_replaced(runs):
    """--blend, tolerance 0: the lit frame is baked for its own sun first (the night frame keeps its
    exposure, which the driver's plan reads from that bake), the night frame bakes nothing; two
    Cycles threads per task on the 2-CPU cluster, and each worker process replaced after 2 tasks."""
    _ok(runs["blend_cluster"])
    root = runs["root"]
    report = _report(runs["blend_cluster"], root / "blend-cluster", "scene")
    assert report["complete"] is True and [f["name"] for f in report["frames"]] == BLEND_NAMES
    assert report["scene"]["source"] == str(root / "scene.blend")
    lit, night = report["frames"]
    assert (lit["sky"]["kind"], night["sky"]["kind"]) == ("bake", "night")
    assert lit["sun_elevation_deg"] == 10.0 and night["sun_elevation_deg"] == -19.0
    assert night["exposure_ev"] == lit["exposure_ev"] == pytest.approx(lit["sky"]["exposure_ev"], abs=1e-6)
    assert lit["sky"]["rebaked"] is True and night["sky"]["rebaked"] is False
    # The night keeps a black sky: the lit frame is far brighter.
    lit_pixels, night_pixels = (_pixels(root / "blend-cluster" / f"{name}.exr")[..., :3] for name in BLEND_NAMES)
    assert lit_pixels.mean() > 10 * night_pixels.mean()
    assert report["time_lapse"]["sky_bakes"] == 1 and report["time_lapse"]["night"] == 1
    cluster = report["cluster"]
    assert (cluster["threads_per_worker"], cluster["tasks_per_worker"]) == (2, 2)
    assert report["render"]["threads"] == 2
    assert [f["aerial_perspective"]["enabled"] for f in report["frames"]] == [False, False]
    assert sorted(b["bake"] for b in cluster["bakes"]) == ["clouds", f"sky-{lit['sky']['hash']}"]
    # Its one multiple-scattering table (the sky's: aerial perspective is off) was computed by the
    # driver into the --cache folder, which the workers read: none of them computed it.
    tables = cluster["multiple_scattering_tables"]
    assert [t["uses"] for t in tables] == [["sky"]]
    assert _cached(root / "blend-cache", "sky-tables", ".npz") == [f"ms-{tables[0]['key']}.npz"]
    assert all(keys == [] for _task, keys in _tables_computed_by_tasks(report))
    tasks = [b["worker"]["pid"] for b in cluster["bakes"]] + [a["worker"]["pid"] for f in report["frames"]
                                                              for a in f["attempts"]]
    assert len(tasks) == 4
    assert max(tasks.count(pid) for pid in tasks) <= 2 and len(set(tasks)) >= 2
