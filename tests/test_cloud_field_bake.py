"""Baking a cloud field (kernels/clouds/field_bake.py, visibility.py): frustum culling, the
far limit, voxels from the camera, the memory budget, re-baking only what changed, merged
grids against per-cloud ones, index.json and the command line."""
import json
import math
import os

import numpy as np
import pytest

from kernels.clouds import __main__ as cli
from kernels.clouds import field_bake, vdb_io
from kernels.clouds.field_bake import (MERGE_ARRAYS, FieldTooLarge, bake_field, cloud_box_m, merge_bytes,
                                       plan_field_bake, quantized_voxel_m)
from kernels.clouds.population import FieldSpec, generate_field, write_field
from kernels.clouds.visibility import PinholeCamera
from kernels import scene_needs


@pytest.fixture(scope="module")
def field():
    return generate_field(FieldSpec(region_size_m=(9000.0, 6000.0), coverage=0.15, seed=7,
                                    size_min_m=200.0, size_max_m=900.0))


def _camera(far_m=200000.0):
    # On the ground at the region's west edge, looking east and a little up.
    return PinholeCamera.look_at((-4500.0, 0.0, 2.0), (0.0, 0.0, 900.0), math.radians(54.43), (480, 300),
                                 far_m=far_m)


def _corners(lo, hi):
    return np.array([[(lo, hi)[i >> k & 1][k] for k in range(3)] for i in range(8)])


def test_culling_is_conservative_and_counted(field):
    camera = _camera()
    plan = plan_field_bake(field, camera=camera)
    statuses = [p.status for p in plan.clouds]
    assert plan.counts == {s: statuses.count(s) for s in ("bake", "outside", "far")}
    assert plan.counts["outside"] > 0 and plan.counts["bake"] > 0
    # A skipped cloud projects nowhere into the image: no corner of its box is in front of
    # the camera inside the field of view (the view is checked with the camera's own
    # pinhole projection, independently of the frustum planes).
    eye = np.asarray(camera.location_m)
    forward, up = np.asarray(camera.forward), np.asarray(camera.up)
    right = np.cross(forward, up)
    tan_x = math.tan(camera.horizontal_fov_rad / 2)
    tan_y = tan_x * camera.resolution[1] / camera.resolution[0]
    for p in plan.clouds:
        lo, hi = cloud_box_m(p.cloud.description)
        # Sample the box densely: any sample inside the view means the cloud is visible.
        g = np.linspace(0.0, 1.0, 7)
        pts = lo + (hi - lo) * np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
        rel = pts - eye
        depth = rel @ forward
        with np.errstate(divide="ignore", invalid="ignore"):
            inside = (depth > 0) & (np.abs(rel @ right) <= tan_x * depth) & (np.abs(rel @ up) <= tan_y * depth)
        if p.status == "outside":
            assert not inside.any(), p.cloud.name


def test_far_limit_skips_only_distant_clouds(field):
    near = plan_field_bake(field, camera=_camera(far_m=3000.0))
    for p in near.clouds:
        if p.status == "far":
            assert p.distance_m > 3000.0
        if p.status == "bake":
            assert p.distance_m <= 3000.0
    assert near.counts["far"] > 0


def _in_view(camera, points):
    """Which of ``points`` (n × 3) lie inside the camera's frustum, tested pixel by pixel: their
    projection on the image plane within the frame."""
    forward, up = np.asarray(camera.forward), np.asarray(camera.up)
    right = np.cross(forward, up)
    rel = points - np.asarray(camera.location_m)
    depth = rel @ forward
    half_x = math.tan(0.5 * camera.horizontal_fov_rad)
    half_y = half_x * camera.resolution[1] / camera.resolution[0]
    with np.errstate(divide="ignore", invalid="ignore"):
        x, y = (rel @ right) / depth, (rel @ up) / depth
    return (depth > 0) & (np.abs(x) <= half_x) & (np.abs(y) <= half_y)


def test_the_nearest_point_in_view_against_a_fine_grid_of_the_box():
    """distance_in_view against brute force: the box filled with a 48³ grid of points, those the
    camera sees (projected inside the frame), the nearest of them.  Boxes overhead, beside,
    straddling the frame's edges and in its middle."""
    rng = np.random.default_rng(11)
    camera = _camera()
    checked = 0
    for _ in range(80):
        centre = np.array([-4500.0, 0.0, 2.0]) + rng.uniform([-2000, -3000, 100], [6000, 3000, 2500])
        half = rng.uniform(100.0, 1500.0, 3)
        lo, hi = centre - half, centre + half
        axes = [np.linspace(lo[k], hi[k], 48) for k in range(3)]
        points = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        seen = points[_in_view(camera, points)]
        computed = camera.distance_in_view(lo, hi)
        if len(seen) == 0:
            assert computed == math.inf or computed >= camera.distance_to_box(lo, hi)
            continue
        brute = float(np.linalg.norm(seen - np.asarray(camera.location_m), axis=1).min())
        spacing = float(np.linalg.norm((hi - lo) / 47.0))
        assert computed <= brute + 1e-6, (lo, hi, computed, brute)
        assert computed >= brute - 3.0 * spacing, (lo, hi, computed, brute)
        assert computed >= camera.distance_to_box(lo, hi) - 1e-6
        checked += 1
    assert checked > 40


def test_automatic_voxels_are_about_one_pixel_at_the_nearest_point_in_view(field):
    camera = _camera()
    plan = plan_field_bake(field, camera=camera)
    for p in plan.clouds:
        lo, hi = cloud_box_m(p.cloud.description)
        distance = camera.distance_in_view(lo, hi)
        if not math.isfinite(distance):
            distance = camera.distance_to_box(lo, hi)
        wanted = scene_needs.cloud_voxel_size_m(float(np.max(hi - lo)), distance,
                                                camera.horizontal_fov_rad, camera.resolution[0], min_voxels_across=8)
        # Rounded down to a power of √2: never coarser than a pixel, less than √2 finer.
        assert wanted / math.sqrt(2) - 1e-9 <= p.voxel_size_m <= wanted + 1e-9
        k = 2 * math.log2(p.voxel_size_m)
        assert abs(k - round(k)) < 1e-6
    distances = np.array([p.distance_m for p in plan.clouds if p.status == "bake"])
    voxels = np.array([p.voxel_size_m for p in plan.clouds if p.status == "bake"])
    assert voxels[np.argmax(distances)] > voxels[np.argmin(distances)]


def test_quantized_voxels_are_powers_of_root_two_not_above_the_input():
    for v in (0.37, 1.0, 1.4142, 3.0, 40.0, 999.0):
        q = quantized_voxel_m(v)
        assert q <= v * (1 + 1e-9) and q > v / math.sqrt(2)


def test_memory_budget_refuses_or_coarsens_with_the_numbers(field):
    full = plan_field_bake(field, voxel_size_m=10.0)
    budget = full.estimated_bytes // 6
    with pytest.raises(FieldTooLarge) as refused:
        plan_field_bake(field, voxel_size_m=10.0, memory_budget_bytes=budget, over_budget="refuse")
    assert str(refused.value).startswith("memory_budget: ")
    assert f"{full.estimated_bytes / 2 ** 20:,.0f} MiB" in str(refused.value)
    coarse = plan_field_bake(field, voxel_size_m=10.0, memory_budget_bytes=budget)
    assert coarse.coarsening > 1.0 and coarse.estimated_bytes <= budget
    assert coarse.requested_bytes == full.estimated_bytes
    assert "coarsened" in coarse.message and f"{coarse.coarsening:.2f}" in coarse.message
    for p in coarse.clouds:
        assert p.voxel_size_m == pytest.approx(10.0 * coarse.coarsening)


def test_bake_writes_index_reuses_unchanged_clouds_and_merged_grids_conserve_density(tmp_path, field):
    plan = plan_field_bake(field, voxel_size_m=60.0)
    index = bake_field(field, str(tmp_path / "per"), plan)
    on_disk = json.loads((tmp_path / "per" / "index.json").read_text())
    assert on_disk == json.loads(json.dumps(index))
    report = index["report"]
    assert report["baked"] == len(field.clouds) and report["reused"] == 0
    assert report["peak_rss_bytes"] > 0 and report["threads"] == 2
    for entry in index["clouds"]:
        meta = vdb_io.read_metadata(str(tmp_path / "per" / entry["file"]))
        assert meta["content_hash"] == entry["content_hash"] and meta["voxel_size_m"] == 60.0
    again = bake_field(field, str(tmp_path / "per"), plan)
    assert again["report"]["reused"] == len(field.clouds) and again["report"]["baked"] == 0

    merged = bake_field(field, str(tmp_path / "merged"), plan, mode="merged")
    assert len(merged["volumes"]) < len(index["volumes"])

    def total(folder, files):
        s = 0.0
        for name in files:
            grid = vdb_io.read_density(os.path.join(folder, name))
            lo, hi = grid.evalActiveVoxelBoundingBox()
            values = np.zeros(tuple(int(h - l + 1) for l, h in zip(lo, hi)), dtype=np.float32)
            grid.copyToArray(values, ijk=tuple(int(v) for v in lo))
            s += float(values.sum(dtype=np.float64))
        return s
    per_cloud = total(str(tmp_path / "per"), [v["file"] for v in index["volumes"]])
    summed = total(str(tmp_path / "merged"), [v["file"] for v in merged["volumes"]])
    assert summed == pytest.approx(per_cloud, rel=1e-6)
    # The merge copies each cloud's active box into dense arrays: the plan's merge estimate
    # bounds the largest one from the cloud boxes, so a merged plan counts it up front.
    largest = 0
    for entry in index["clouds"]:
        grid = vdb_io.read_density(str(tmp_path / "per" / entry["file"]))
        if grid.activeVoxelCount():
            lo, hi = grid.evalActiveVoxelBoundingBox()
            largest = max(largest, int(np.prod([h - l + 1 for l, h in zip(lo, hi)])))
    pairs = [(p.cloud.description, p.voxel_size_m) for p in plan.clouds if p.status == "bake"]
    assert merge_bytes(pairs, 0) >= MERGE_ARRAYS * 4 * largest > 0
    planned_merge = plan_field_bake(field, voxel_size_m=60.0, mode="merged")
    assert planned_merge.estimated_bytes == plan.estimated_bytes + merge_bytes(pairs, plan.estimated_bytes)
    # A budget the per-cloud bake fits but the merge does not: the merged bake is refused
    # before anything is baked, naming the budget.
    budget = (plan.estimated_bytes + planned_merge.estimated_bytes) // 2
    assert plan_field_bake(field, voxel_size_m=60.0, memory_budget_bytes=budget).coarsening == 1.0
    with pytest.raises(FieldTooLarge, match="memory_budget: "):
        plan_field_bake(field, voxel_size_m=60.0, memory_budget_bytes=budget, over_budget="refuse", mode="merged")
    with pytest.raises(ValueError, match="--mode: must be one of per-cloud, merged"):
        plan_field_bake(field, voxel_size_m=60.0, mode="dense")


def test_merged_by_azimuth_groups_lie_in_one_sector_and_a_changed_group_is_a_new_file(tmp_path, field):
    # The add-on's grids: per voxel size, medium and 5° of camera azimuth, each within its
    # sector (the one aerial-perspective slice it gets), density conserved, named by content.
    camera = _camera()
    plan = plan_field_bake(field, voxel_size_m=60.0, camera=camera)
    cache = str(tmp_path / "cache")
    per = bake_field(field, str(tmp_path / "per"), plan, cache_dir=cache)
    merged = bake_field(field, str(tmp_path / "m"), plan, mode="merged", cache_dir=cache, merge_azimuth_deg=5.0)
    assert merged["report"]["reused"] == merged["report"]["baked"] + merged["report"]["reused"]   # from the cache
    by_name = {p.cloud.name: p for p in plan.clouds}
    eye = np.asarray(camera.location_m)
    for volume in merged["volumes"]:
        for name in volume["clouds"]:
            lo, hi = cloud_box_m(by_name[name].cloud.description)
            centre = 0.5 * (lo + hi) - eye
            assert abs(math.degrees(math.atan2(centre[1], centre[0])) - volume["azimuth_deg"]) <= 2.5 + 1e-9
    sectors = {v["azimuth_deg"] for v in merged["volumes"]}
    assert len(sectors) >= 2 and len(merged["volumes"]) < len(per["volumes"])
    members = sorted(n for v in merged["volumes"] for n in v["clouds"])
    assert members == sorted(n for v in per["volumes"] for n in v["clouds"])
    # One cloud fewer: its group is a new file, the old one is gone, the others are reused.
    fewer = field_bake.FieldBakePlan([p for p in plan.clouds if p.cloud.name != members[0]], plan.coarsening,
                                     plan.estimated_bytes, plan.requested_bytes, plan.message, plan.counts)
    again = bake_field(field, str(tmp_path / "m"), fewer, mode="merged", cache_dir=cache, merge_azimuth_deg=5.0)
    old, new = {v["file"] for v in merged["volumes"]}, {v["file"] for v in again["volumes"]}
    assert len(old - new) == 1 and len(new - old) <= 1
    assert sorted(f for f in os.listdir(tmp_path / "m") if f.endswith(".vdb")) == sorted(new)
    assert sum(1 for v in again["volumes"] if v["reused"]) == len(new & old)
    with pytest.raises(ValueError, match="^merge_azimuth_deg: "):
        bake_field(field, str(tmp_path / "m"), plan, mode="merged", merge_azimuth_deg=0.0)


def test_cli_generates_and_bakes_a_field(tmp_path, capsys):
    out = tmp_path / "field.json"
    assert cli.main(["field", "--type", "cumulus", "--coverage", "0.1", "--region", "5000x4000", "--seed", "1",
                     "--size-min", "200", "--size-max", "600", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "clouds" in printed and "coverage" in printed
    baked = tmp_path / "baked"
    assert cli.main(["bake", "--field", str(out), "--voxel", "60", "--out-dir", str(baked), "--quiet"]) == 0
    printed = capsys.readouterr().out
    for word in ("index", "clouds", "voxels", "time", "peak memory"):
        assert word in printed
    index = json.loads((baked / "index.json").read_text())
    assert index["report"]["baked"] == len(json.loads(out.read_text())["clouds"])
    # Culling from the command line: a camera looking away from the whole region bakes nothing.
    assert cli.main(["bake", "--field", str(out), "--out-dir", str(tmp_path / "away"), "--quiet",
                     "--camera", "0,-30000,2", "--look-at", "0,-60000,500"]) == 0
    assert "0 baked" in capsys.readouterr().out


@pytest.mark.parametrize("argv, option", [
    (["bake", "--field", "missing.json", "--voxel", "40", "--out-dir", "x"], "--field"),
    (["bake", "--field", "FIELD", "--voxel", "40"], "--out-dir"),
    (["bake", "--field", "FIELD", "--voxel", "-4", "--out-dir", "x"], "--voxel"),
    (["bake", "--field", "FIELD", "--out-dir", "x"], "--voxel"),
    (["bake", "--field", "FIELD", "--voxel", "40", "--out-dir", "x", "--memory-budget-mib", "0"],
     "--memory-budget-mib"),
    (["bake", "--field", "FIELD", "--out-dir", "x", "--camera", "0,0,2"], "--look-at"),
    (["bake", "--field", "BROKEN", "--voxel", "40", "--out-dir", "x"], "--field"),
])
def test_cli_bake_bad_input_exits_2_naming_the_option(tmp_path, capsys, field, argv, option):
    good = tmp_path / "field.json"
    write_field(field, str(good))
    broken = tmp_path / "broken.json"
    broken.write_text('{"kind": "skyaddon.cloud_field", "format": 1, "clouds": "many"}')
    argv = [str(good) if a == "FIELD" else str(broken) if a == "BROKEN" else
            str(tmp_path / a) if a in ("x", "missing.json") else a for a in argv]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"python -m kernels.clouds: error: {option}: "), err
