"""The pieces of a distributed render that need no Ray and no Blender scene.

* the request hash changes with every input that changes pixels and with nothing else;
* ``--resume`` skips a frame only when its outputs are byte-for-byte what was recorded;
* two processes that need the same bake at the same time bake it once (a lock), and a
  cache file is replaced only when it is missing or damaged, never while intact;
* the progress line's ETA is remaining × elapsed / finished;
* a worker whose ``--blend`` file is not the driver's (another version at the same path) refuses it.
"""
import dataclasses
import hashlib
import json
import multiprocessing
import os
import time
import types

import pytest
from hypothesis import given, settings, strategies as st

from addon_helpers import addon_module, enable_addon

pytestmark = pytest.mark.blender




@pytest.fixture(scope="module")
def m():
    """The cluster modules as the loaded extension holds them (they import kernels.common)."""
    enable_addon()
    return types.SimpleNamespace(**{name: addon_module(f"skyaddon.cluster.{name}")
                                    for name in ("bake_cache", "plan", "progress", "frame_task")})

VERSIONS = {"skyaddon": "0.1.0", "kernels": "0.1.0"}
FIELDS = {"scene_name": "skyline-sunset", "quality": "preview", "width": 32, "height": 20, "samples": 2,
          "seed": None, "clouds": True, "voxel_size_m": 80.0, "out_dir": "/a", "basename": "x",
          "argv": ["render"], "save_blend": "", "sun_elevations_deg": [10.0, 5.0]}


def test_frames_are_named_as_the_serial_pipeline_names_them(m):
    assert [f.name for f in m.plan.frames_for("s", [])] == ["s"]
    frames = m.plan.frames_for("s", [(10, None), (5, 30.0)])
    assert [f.name for f in frames] == ["s_f000", "s_f001"]
    assert (frames[1].sun_elevation_deg, frames[1].sun_azimuth_deg) == (5.0, 30.0)
    assert frames[0].sun_azimuth_deg is None


pixel_changes = st.sampled_from([("width", 33), ("samples", 3), ("seed", 7), ("clouds", False),
                                 ("voxel_size_m", 80.5), ("quality", "final"), ("scene_name", "midday")])
name_changes = st.sampled_from([("out_dir", "/b"), ("basename", "y"), ("argv", ["render", "--resume"]),
                                ("save_blend", "/c.blend"), ("sun_elevations_deg", [1.0])])


@settings(max_examples=40, deadline=None)
@given(change=pixel_changes, placing=name_changes, elevation=st.floats(-20, 90), azimuth=st.floats(0, 360))
def test_request_hash_follows_the_pixels_only(m, change, placing, elevation, azimuth):
    frame = m.plan.Frame(0, "x", elevation, azimuth)
    base = m.plan.request_hash(FIELDS, frame, VERSIONS)
    assert m.plan.request_hash(dict(FIELDS, **dict([placing])), frame, VERSIONS) == base
    assert m.plan.request_hash(dict(FIELDS, **dict([change])), frame, VERSIONS) != base
    assert m.plan.request_hash(FIELDS, dataclasses.replace(frame, sun_elevation_deg=elevation + 0.25),
                             VERSIONS) != base
    assert m.plan.request_hash(FIELDS, frame, dict(VERSIONS, kernels="0.2.0")) != base
    assert m.plan.request_hash(FIELDS, frame, VERSIONS, {"blend_sha256": "ab"}) != base
    # The frame's index and name place the output; they are not pixels.
    assert m.plan.request_hash(FIELDS, dataclasses.replace(frame, index=4, name="z"), VERSIONS) == base


def _finished(m, tmp_path, frames):
    records = []
    for frame in frames:
        outputs, digests = {}, {}
        for kind in ("png", "exr"):
            path = tmp_path / f"{frame.name}.{kind}"
            path.write_bytes(os.urandom(64))
            outputs[kind], digests[kind] = str(path), m.plan.file_sha256(path)
        records.append({"name": frame.name, "status": "done", "outputs": outputs, "outputs_sha256": digests,
                        "request_hash": m.plan.request_hash(FIELDS, frame, VERSIONS)})
    return {"frames": records}


def test_resume_skips_only_intact_frames_of_the_same_request(m, tmp_path):
    frames = m.plan.frames_for("s", [(10, None), (5, None), (2, None), (1, None)])
    hashes = [m.plan.request_hash(FIELDS, f, VERSIONS) for f in frames]
    report = _finished(m, tmp_path, frames)
    assert set(m.plan.resumable(report, frames, hashes)) == {0, 1, 2, 3}
    # One byte changed in frame 1's EXR, frame 2's PNG deleted, frame 3 failed last time.
    exr = tmp_path / "s_f001.exr"
    data = bytearray(exr.read_bytes())
    data[10] ^= 1
    exr.write_bytes(bytes(data))
    (tmp_path / "s_f002.png").unlink()
    report["frames"][3]["status"] = "failed"
    assert set(m.plan.resumable(report, frames, hashes)) == {0}
    # A different request (another sample count) resumes nothing.
    other = [m.plan.request_hash(dict(FIELDS, samples=9), f, VERSIONS) for f in frames]
    assert m.plan.resumable(report, frames, other) == {}
    assert m.plan.resumable(None, frames, hashes) == {}


def test_read_report_tolerates_missing_and_broken_files(m, tmp_path):
    assert m.plan.read_report(tmp_path / "none.json") is None
    (tmp_path / "bad.json").write_text("{not json")
    assert m.plan.read_report(tmp_path / "bad.json") is None
    (tmp_path / "list.json").write_text("[1, 2]")
    assert m.plan.read_report(tmp_path / "list.json") is None
    (tmp_path / "ok.json").write_text(json.dumps({"frames": []}))
    assert m.plan.read_report(tmp_path / "ok.json") == {"frames": []}


def test_install_writes_missing_or_damaged_files_and_keeps_intact_ones(m, tmp_path):
    source = tmp_path / "src"
    source.mkdir()
    (source / "a.vdb").write_bytes(b"cloud" * 100)
    (source / "sky-1.exr").write_bytes(b"sky" * 50)
    packed = m.bake_cache.pack([source / "a.vdb", source / "sky-1.exr", source / "a.vdb"])
    assert [p["name"] for p in packed] == ["a.vdb", "sky-1.exr"]
    cache = tmp_path / "cache"
    first = m.bake_cache.install(packed, cache)
    assert [e["written"] for e in first] == [True, True]
    assert (cache / "a.vdb").read_bytes() == b"cloud" * 100
    stat = (cache / "a.vdb").stat()
    assert [e["written"] for e in m.bake_cache.install(packed, cache)] == [False, False]
    assert (cache / "a.vdb").stat().st_mtime_ns == stat.st_mtime_ns
    (cache / "a.vdb").write_bytes(b"cloud" * 60)          # truncated by a crash elsewhere
    assert [e["written"] for e in m.bake_cache.install(packed, cache)] == [True, False]
    assert (cache / "a.vdb").read_bytes() == b"cloud" * 100
    assert sorted(p for p in os.listdir(cache) if not p.endswith(".lock")) == ["a.vdb", "sky-1.exr"]


def test_install_refuses_damaged_transfers_and_path_names(m, tmp_path):
    entry = m.bake_cache.pack([__file__])[0]
    with pytest.raises(m.bake_cache.BakeTransferError, match="SHA-256"):
        m.bake_cache.install([dict(entry, data=entry["data"][:-1])], tmp_path)
    for name in ("../x.vdb", "a/b.vdb", "", ".."):
        with pytest.raises(ValueError, match="bake file name"):
            m.bake_cache.install([dict(entry, name=name)], tmp_path)
    assert not any(p.endswith(".vdb") for p in os.listdir(tmp_path))


def _bake_once(m, folder, start, results):
    """One process of the race: wait for the others, then ask for the bake."""
    target = os.path.join(folder, "cloud.vdb")
    content = b"voxels" * 1000

    def bake():
        with open(os.path.join(folder, "bakes.log"), "a") as log:
            log.write(f"{os.getpid()}\n")
        time.sleep(0.4)                         # long enough for the other processes to arrive
        m.bake_cache.write_bytes_atomic(target, content)
        return target

    def find():
        ok = os.path.isfile(target) and m.plan.file_sha256(target) == hashlib.sha256(content).hexdigest()
        return target if ok else None

    start.wait(timeout=60)                      # all three ask at once
    results.put(m.bake_cache.bake_once(folder, "cloud-key", bake, find))


def test_two_processes_needing_the_same_bake_bake_it_once(m, tmp_path):
    # Forked processes: each takes the lock with its own open file, as separate workers do.
    context = multiprocessing.get_context("fork")
    start, results = context.Barrier(3), context.Queue()
    processes = [context.Process(target=_bake_once, args=(m, str(tmp_path), start, results)) for _ in range(3)]
    for process in processes:
        process.start()
    outcomes = sorted((results.get(timeout=60) for _ in processes), key=lambda r: r[1])
    for process in processes:
        process.join(timeout=60)
    assert all(p.exitcode == 0 for p in processes)
    assert [baked for _path, baked in outcomes] == [False, False, True]
    assert {path for path, _baked in outcomes} == {str(tmp_path / "cloud.vdb")}
    assert len((tmp_path / "bakes.log").read_text().split()) == 1
    assert (tmp_path / "cloud.vdb").read_bytes() == b"voxels" * 1000


def test_eta_is_remaining_times_elapsed_per_finished_frame(m):
    now = [100.0]
    lines = []
    bar = m.progress.Progress(4, lines.append, clock=lambda: now[0])
    now[0] = 130.0
    bar.frame_finished("f000", "host:1", 30.0)
    assert bar.eta_seconds() == pytest.approx(90.0)
    assert lines[-1] == "skyaddon: [1/4] frame f000 rendered on host:1 in 30.0 s; 1 done, ETA 1:30"
    now[0] = 140.0
    bar.frame_finished("f001", None, 0.0, error="boom")
    assert bar.eta_seconds() == pytest.approx(40.0) and "1 failed" in lines[-1] and "FAILED: boom" in lines[-1]
    now[0] = 200.0
    bar.frame_finished("f002", "h:2", 1.0)
    bar.frame_finished("f003", "h:2", 1.0)
    assert lines[-1].endswith("ETA 0:00") and len(lines) == 4
    assert m.progress.format_seconds(3725) == "1:02:05"


@pytest.mark.parametrize("argv, option", [
    (["render", "--workers", "2"], "--workers: only with --cluster"),
    (["render", "--resume"], "--resume: only with --cluster"),
    (["render", "--threads-per-worker", "2"], "--threads-per-worker: only with --cluster"),
    (["render", "--tasks-per-worker", "2"], "--tasks-per-worker: only with --cluster"),
    (["render", "--cluster", "local", "--tasks-per-worker", "0"], "--tasks-per-worker"),
    (["render", "--cluster", "head:6379", "--workers", "2"], "--workers: only with --cluster local"),
    (["render", "--cluster", " "], "--cluster: expected 'local'"),
    (["render", "--cluster", "local", "--workers", "0"], "--workers"),
])
def test_cluster_options_are_checked_before_anything_starts(capsys, argv, option):
    cli = enable_addon().skyaddon.cli
    assert cli.main(argv) == 2
    errors = [line for line in capsys.readouterr().err.splitlines() if line.startswith("skyaddon: error:")]
    assert len(errors) == 1 and option in errors[0], errors


def test_an_unusable_cache_folder_is_refused_naming_the_option(capsys, tmp_path):
    cli = enable_addon().skyaddon.cli
    blocker = tmp_path / "file"
    blocker.write_text("x")
    for extra in ([], ["--cluster", "local"]):
        # Bad input, refused before any work: exit status 2, serial or on the cluster.
        assert cli.main(["render", "--cache", str(blocker / "cache"), "--out", str(tmp_path / "out"), *extra]) == 2
        errors = [line for line in capsys.readouterr().err.splitlines() if line.startswith("skyaddon: error:")]
        assert len(errors) == 1 and errors[0].startswith("skyaddon: error: --cache: cannot create cache folder")


def test_a_bad_request_on_the_cluster_fails_like_a_serial_one_before_ray_starts(capsys, tmp_path):
    cli = enable_addon().skyaddon.cli
    assert cli.main(["render", "--cluster", "local", "--quality", "ultra", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "unknown preset 'ultra'" in err and "Ray" not in err
    assert list(tmp_path.iterdir()) == []


def test_a_worker_refuses_a_blend_file_that_is_not_the_drivers(m, tmp_path):
    path = tmp_path / "shot.blend"
    path.write_bytes(b"BLENDER-v500" + bytes(range(256)))
    fields = {"blend_path": str(path)}
    digest = m.plan.file_sha256(path)
    m.frame_task.check_blend(fields, {"blend_sha256": digest})          # the driver's file: rendered
    m.frame_task.check_blend({"blend_path": ""}, {})                    # no --blend: nothing to check
    data = bytearray(path.read_bytes())
    data[-1] ^= 1                                                       # one bit of another version
    path.write_bytes(bytes(data))
    with pytest.raises(Exception, match=r"^--blend: .*shot\.blend on this machine is not the driver's file"):
        m.frame_task.check_blend(fields, {"blend_sha256": digest})
    # A file missing on this machine is left to the request's validation, which names --blend too.
    path.unlink()
    m.frame_task.check_blend(fields, {"blend_sha256": digest})
