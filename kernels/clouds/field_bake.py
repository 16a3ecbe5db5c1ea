"""Bake a cloud field: only the clouds the camera needs, at the voxels it needs, both cores.

:func:`plan_field_bake` decides per cloud (:class:`PlannedCloud`):

* **visibility** — with a camera (:mod:`.visibility`), a cloud whose box lies outside the
  view frustum is skipped ("outside"), one whose nearest point is beyond the far limit is
  skipped ("far");
* **voxel size** — an explicit size for every cloud, or about one pixel at the cloud's
  nearest point in view (``pixels_per_voxel``; :meth:`.visibility.PinholeCamera.distance_in_view`), at least 1/8 of its extent; automatic sizes are
  rounded down to a power of √2 so that clouds share sizes (cache hits, mergeable grids);
* **detail** — octaves of noise finer than two voxels are left out
  (:meth:`.description.NoiseSettings.band_limited`): they would only alias;
* **memory** — the grids' memory is bounded above from the elements' boxes
  (:func:`.bricks.estimate_bytes`: leaves of 2200 B).  Over ``memory_budget_bytes`` the
  bake is refused (``over_budget="refuse"``, :class:`FieldTooLarge` stating the bytes) or
  every voxel is coarsened by powers of √2 until the estimate fits ("coarsen", the
  default), and the plan says by how much.  For ``mode="merged"`` the estimate also holds
  the merge (:func:`merge_bytes`): each cloud is copied into dense arrays of its box.

:func:`bake_field` then bakes the planned clouds with :func:`.bake.bake_cloud` on a pool of
``threads`` workers (one brick thread each, biggest clouds first; the C kernel releases the
GIL), so both cores work even when the clouds are small, and writes ``index.json``.  Each
cloud's file is reused when it already holds the same content hash, so a re-bake touches
only the clouds that changed.  ``mode="per-cloud"`` writes one VDB per cloud (one Volume
object each); ``mode="merged"`` also sums the clouds of each (voxel size, medium) group into
one grid (one Volume object per group).  ``bench/cloud_field.py`` measures both in Cycles;
docs/BENCHMARKS.md has the numbers and the choice.
"""
from __future__ import annotations

import concurrent.futures
import json
import math
import os
import resource
import time
from dataclasses import dataclass, field as dataclass_field
from typing import Optional

import numpy as np

from .. import KERNEL_VERSION, artefacts, common
from ..openvdb_module import get_openvdb
from . import vdb_io
from .bake import bake_cloud
from .bricks import LEAF_BYTES, BakeTooLarge, estimate_bytes
from .visibility import PinholeCamera

DEFAULT_MEMORY_BUDGET_BYTES = 4 * 2 ** 30
"""4 GiB of grids for a whole field (Cycles holds them all while it renders)."""
MODES = ("per-cloud", "merged")
INDEX_FORMAT = 1
MAX_COARSENING = 64.0


class FieldTooLarge(BakeTooLarge):
    """A field whose grids would exceed the memory budget (``over_budget="refuse"``)."""

    def __init__(self, bytes_needed, limit_bytes):
        MemoryError.__init__(self, f"memory_budget: the field's grids need about "
                                   f"{bytes_needed / 2 ** 20:,.0f} MiB, more than the budget of "
                                   f"{limit_bytes / 2 ** 20:,.0f} MiB; raise the budget, use larger "
                                   f"voxels or allow coarsening")
        self.bytes_needed = int(bytes_needed)
        self.limit_bytes = int(limit_bytes)


def baked_description(description, voxel_size_m: float):
    """What a field bakes for a cloud at ``voxel_size_m``: its noise without the octaves
    finer than two voxels (:meth:`.description.NoiseSettings.band_limited`)."""
    import dataclasses
    return dataclasses.replace(description, noise=description.noise.band_limited(voxel_size_m))


def quantized_voxel_m(voxel_m: float) -> float:
    """The largest power of √2 (times 1 m) that is ≤ ``voxel_m``."""
    k = math.floor(2.0 * math.log2(voxel_m) + 1e-9)
    return round(2.0 ** (k / 2.0), 9)


def cloud_box_m(description):
    """World box (lo, hi) of the positive elements' influence grown by the warp margin:
    every voxel σt > 0 lies inside it."""
    noise = description.noise
    margin = noise.warp_amplitude_m if noise.warp_octaves > 0 else 0.0
    boxes = [e.world_bounds_m(margin) for e in description.elements if not e.negative]
    return np.min([b[0] for b in boxes], axis=0), np.max([b[1] for b in boxes], axis=0)


@dataclass
class PlannedCloud:
    """One cloud of a plan: ``status`` "bake", "outside" or "far"; ``voxel_size_m`` (after
    any coarsening); ``estimated_bytes`` of its grid (upper bound); ``distance_m`` from the
    camera and ``azimuth_rad`` of its box centre seen from the camera (atan2(Δy, Δx); None
    without one)."""

    cloud: object
    status: str
    voxel_size_m: float
    estimated_bytes: int
    distance_m: Optional[float]
    azimuth_rad: Optional[float] = None


@dataclass
class FieldBakePlan:
    clouds: list
    coarsening: float
    estimated_bytes: int
    requested_bytes: int
    message: str
    counts: dict = dataclass_field(default_factory=dict)


MERGE_ARRAYS = 3
"""Dense float32 arrays of one cloud's box that :func:`_merge_group` holds at once: the
cloud's values, the merged grid's values there and their sum."""


def merge_bytes(descriptions_and_voxels, grids_bytes):
    """Upper bound of what the merge adds to the per-cloud bake (bytes): the merged grids,
    at most the sum of the clouds' grids ``grids_bytes``, plus :data:`MERGE_ARRAYS` dense
    float32 arrays of the largest cloud box in voxels (``(description, voxel_m)`` pairs)."""
    largest = 0
    for description, voxel in descriptions_and_voxels:
        lo, hi = cloud_box_m(description)
        largest = max(largest, int(np.prod(np.floor((np.asarray(hi) - np.asarray(lo)) / voxel) + 2)))
    return int(grids_bytes) + MERGE_ARRAYS * 4 * largest


def _grid_bytes(description, voxel):
    noise = description.noise
    margin = noise.warp_amplitude_m if noise.warp_octaves > 0 else 0.0
    _, bricks = estimate_bytes(description, voxel, margin, numpy_path=False)
    return int(bricks * LEAF_BYTES)


def plan_field_bake(field, *, voxel_size_m: Optional[float] = None, camera: Optional[PinholeCamera] = None,
                    pixels_per_voxel: float = 1.0, memory_budget_bytes: int = DEFAULT_MEMORY_BUDGET_BYTES,
                    over_budget: str = "coarsen", mode: str = "per-cloud") -> FieldBakePlan:
    """Which clouds to bake at which voxel size (module docstring); ``mode`` is the bake's
    (:func:`bake_field`): "merged" counts the merge in the memory estimate."""
    if mode not in MODES:
        raise ValueError(f"--mode: must be one of {', '.join(MODES)}, got {mode!r}")
    if voxel_size_m is None and camera is None:
        raise ValueError("--voxel: give a voxel size or a camera (automatic voxels need one)")
    if voxel_size_m is not None:
        voxel_size_m = float(voxel_size_m)
        if not (math.isfinite(voxel_size_m) and voxel_size_m > 0.0):
            raise ValueError(f"--voxel: must be a positive number of metres, got {voxel_size_m!r}")
    if over_budget not in ("coarsen", "refuse"):
        raise ValueError(f"over_budget: must be 'coarsen' or 'refuse', got {over_budget!r}")
    if isinstance(memory_budget_bytes, bool) or not memory_budget_bytes > 0:
        raise ValueError(f"memory_budget: must be > 0 bytes, got {memory_budget_bytes!r}")
    ppv = float(pixels_per_voxel)
    if not (math.isfinite(ppv) and ppv > 0):
        raise ValueError(f"pixels_per_voxel: must be > 0, got {pixels_per_voxel!r}")
    planned = []
    for cloud in field.clouds:
        lo, hi = cloud_box_m(cloud.description)
        distance = azimuth = None
        status = "bake"
        if camera is not None:
            distance = camera.distance_to_box(lo, hi)
            centre = 0.5 * (np.asarray(lo) + np.asarray(hi)) - np.asarray(camera.location_m)
            azimuth = math.atan2(centre[1], centre[0])
            if not camera.sees_box(lo, hi):
                status = "outside"
            elif distance > camera.far_m:
                status = "far"
        if voxel_size_m is not None:
            voxel = voxel_size_m
        else:
            voxel = quantized_voxel_m(camera.voxel_size_m(lo, hi, ppv))
        planned.append(PlannedCloud(cloud, status, voxel, 0, distance, azimuth))
    baked = [p for p in planned if p.status == "bake"]

    def estimate(factor):
        total = 0
        voxels = []
        for p in baked:
            v = p.voxel_size_m * factor if voxel_size_m is not None else quantized_voxel_m(p.voxel_size_m * factor)
            total += _grid_bytes(p.cloud.description, v)
            voxels.append((p.cloud.description, v))
        if mode == "merged":
            total += merge_bytes(voxels, total)
        return total

    requested = estimate(1.0)
    factor, total = 1.0, requested
    message = ""
    if requested > memory_budget_bytes:
        if over_budget == "refuse":
            raise FieldTooLarge(requested, memory_budget_bytes)
        while total > memory_budget_bytes and factor < MAX_COARSENING:
            factor *= math.sqrt(2.0)
            total = estimate(factor)
        if total > memory_budget_bytes:
            raise FieldTooLarge(total, memory_budget_bytes)
        message = (f"memory budget {memory_budget_bytes / 2 ** 20:,.0f} MiB: the grids would need about "
                   f"{requested / 2 ** 20:,.0f} MiB, so every voxel was coarsened {factor:.2f}× "
                   f"(now about {total / 2 ** 20:,.0f} MiB)")
    for p in baked:
        if factor != 1.0:
            p.voxel_size_m = (p.voxel_size_m * factor if voxel_size_m is not None
                              else quantized_voxel_m(p.voxel_size_m * factor * (1 + 1e-9)))
        p.estimated_bytes = _grid_bytes(p.cloud.description, p.voxel_size_m)
    counts = {status: sum(1 for p in planned if p.status == status) for status in ("bake", "outside", "far")}
    return FieldBakePlan(planned, factor, total, requested, message, counts)


def _peak_rss_bytes() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def _medium_key(medium) -> str:
    data = medium.to_dict()
    data.pop("sigma_t_max_per_m")
    return json.dumps(data, sort_keys=True)


def _merge_group(paths, voxel, out_path, metadata):
    """Sum the grids of ``paths`` (same voxel size) into one grid at ``out_path``."""
    merged = vdb_io.new_density_grid(voxel)
    for path in paths:
        grid = vdb_io.read_density(path)
        if grid.activeVoxelCount() == 0:
            continue
        lo, hi = grid.evalActiveVoxelBoundingBox()
        shape = tuple(int(h - l + 1) for l, h in zip(lo, hi))
        ijk = tuple(int(v) for v in lo)
        values = np.zeros(shape, dtype=np.float32)
        grid.copyToArray(values, ijk=ijk)
        existing = np.zeros(shape, dtype=np.float32)
        merged.copyToArray(existing, ijk=ijk)
        merged.copyFromArray(values + existing, ijk=ijk, tolerance=0.0)
    vdb_io.set_metadata(merged, metadata)
    written = vdb_io.write_atomic(out_path, [merged])
    artefacts.record(out_path)   # after the file: a kill in between leaves no checksum, so no reuse
    return written, int(merged.activeVoxelCount())


def bake_field(field, out_dir: str, plan: FieldBakePlan, *, mode: str = "per-cloud", threads: int = 2,
               backend: str = "auto", progress=None, field_path: str = "", cache_dir=None,
               merge_azimuth_deg: Optional[float] = None) -> dict:
    """Bake ``plan`` into ``out_dir`` (module docstring); returns the index written to
    ``out_dir/index.json``.  Clouds go to ``out_dir/clouds/<name>.vdb``, or with
    ``cache_dir`` to ``cache_dir/<content hash>.vdb`` (the add-on's cache: a cloud any field
    baked before is reused, whatever its name).  ``merge_azimuth_deg`` (merged mode, a plan
    with a camera): groups also split by the camera azimuth of the clouds, in bins of that
    width, so each merged grid lies within one bin (the add-on's aerial perspective gives
    each bin one slice of its table)."""
    if mode not in MODES:
        raise ValueError(f"--mode: must be one of {', '.join(MODES)}, got {mode!r}")
    if merge_azimuth_deg is not None and not (math.isfinite(merge_azimuth_deg) and merge_azimuth_deg > 0.0):
        raise ValueError(f"merge_azimuth_deg: must be > 0 degrees, got {merge_azimuth_deg!r}")
    threads = int(threads)
    if threads < 1:
        raise ValueError(f"--threads: must be ≥ 1, got {threads}")
    started = time.perf_counter()
    get_openvdb()   # loaded once, before the worker threads need it
    out_dir = os.path.abspath(out_dir)
    cloud_dir = os.path.join(out_dir, "clouds")
    os.makedirs(cloud_dir, exist_ok=True)
    jobs = sorted((p for p in plan.clouds if p.status == "bake"), key=lambda p: -p.estimated_bytes)
    total = len(jobs)
    results = {}
    done = [0]

    def work(p):
        path = None if cache_dir is not None else os.path.join(cloud_dir, f"{p.cloud.name}.vdb")
        return bake_cloud(baked_description(p.cloud.description, p.voxel_size_m), voxel_size_m=p.voxel_size_m,
                          seed=p.cloud.seed, out_path=path, cache_dir=cache_dir,
                          memory_limit_bytes=max(2 ** 28, 4 * p.estimated_bytes + 2 ** 27),
                          backend=backend, threads=1)

    if progress is not None:
        progress(0.0, f"0/{total} clouds")
    with concurrent.futures.ThreadPoolExecutor(max_workers=threads) as pool:
        futures = {pool.submit(work, p): p for p in jobs}
        for future in concurrent.futures.as_completed(futures):
            p = futures[future]
            results[p.cloud.name] = future.result()
            done[0] += 1
            if progress is not None:
                progress(done[0] / max(total, 1) * (0.9 if mode == "merged" else 1.0),
                         f"{done[0]}/{total} clouds")
    entries, skipped = [], []
    for p in plan.clouds:
        if p.status != "bake":
            skipped.append({"name": p.cloud.name, "type": p.cloud.type, "reason": p.status,
                            "distance_m": p.distance_m})
            continue
        r = results[p.cloud.name]
        entries.append({
            "name": p.cloud.name, "type": p.cloud.type, "file": os.path.relpath(r.path, out_dir),
            "path": r.path,
            "content_hash": r.content_hash, "reused": bool(r.reused_cache), "cache_note": r.cache_note,
            "voxel_size_m": p.voxel_size_m,
            "distance_m": p.distance_m, "active_voxels": int(r.active_voxel_count),
            "file_bytes": int(r.file_bytes), "seconds": float(r.seconds),
            "bounds_min_m": None if r.bounds_min_m is None else [float(v) for v in r.bounds_min_m],
            "bounds_max_m": None if r.bounds_max_m is None else [float(v) for v in r.bounds_max_m],
            "medium": p.cloud.description.medium.to_dict()})
    volumes = []
    if mode == "per-cloud":
        volumes = [{"file": e["file"], "path": e["path"], "clouds": [e["name"]], "voxel_size_m": e["voxel_size_m"],
                    "medium": e["medium"]} for e in entries if e["active_voxels"] > 0]
    else:
        groups = {}
        for e, p in zip(entries, [p for p in plan.clouds if p.status == "bake"]):
            if e["active_voxels"] == 0:
                continue
            sector = 0
            if merge_azimuth_deg is not None and p.azimuth_rad is not None:
                sector = int(round(math.degrees(p.azimuth_rad) / merge_azimuth_deg))
            key = (p.voxel_size_m, _medium_key(p.cloud.description.medium), sector)
            groups.setdefault(key, []).append(e)
        for index, ((voxel, medium_key, sector), members) in enumerate(sorted(groups.items())):
            hashes = [m["content_hash"] for m in members]
            digest = _group_digest(hashes, voxel)
            # Named by content, so a changed group is a new file (Blender reloads a volume
            # only when its path changes).
            name = f"merged-{digest[:16]}.vdb"
            path = os.path.join(out_dir, name)
            try:   # verified (size + SHA-256) before its metadata is trusted
                reuse = artefacts.verify(path) is None and vdb_io.read_metadata(path).get("content_hash") == digest
            except Exception:   # unreadable: merge again
                reuse = False
            medium = dict(json.loads(medium_key))
            medium["sigma_t_max_per_m"] = max(m["medium"]["sigma_t_max_per_m"] for m in members)
            if not reuse:
                _merge_group([m["path"] for m in members], voxel, path,
                             {"content_hash": digest, "kernel_version": KERNEL_VERSION, "voxel_size_m": voxel,
                              "clouds": len(members)})
            volumes.append({"file": name, "path": path, "clouds": [m["name"] for m in members], "voxel_size_m": voxel,
                            "medium": medium, "reused": reuse,
                            "azimuth_deg": None if merge_azimuth_deg is None else sector * merge_azimuth_deg})
        current = {v["file"] for v in volumes}
        for stale in os.listdir(out_dir):   # groups of an earlier bake of this field
            if stale.startswith("merged-") and stale.split(".")[0] + ".vdb" not in current:
                os.remove(os.path.join(out_dir, stale))
    voxels = [e["voxel_size_m"] for e in entries]
    index = {
        "kind": "skyaddon.cloud_field_bake", "format": INDEX_FORMAT, "kernel_version": KERNEL_VERSION,
        "field": field_path, "mode": mode, "clouds": entries, "skipped": skipped, "volumes": volumes,
        "report": {
            "clouds_in_field": len(plan.clouds), "baked": sum(1 for e in entries if not e["reused"]),
            "reused": sum(1 for e in entries if e["reused"]),
            "skipped_outside_view": plan.counts.get("outside", 0), "skipped_beyond_far": plan.counts.get("far", 0),
            "empty": sum(1 for e in entries if e["active_voxels"] == 0),
            "voxel_size_m": {"min": min(voxels), "median": float(np.median(voxels)), "max": max(voxels)}
            if voxels else None,
            "coarsening": plan.coarsening, "memory_message": plan.message,
            "estimated_grid_bytes": plan.estimated_bytes,
            "active_voxels": sum(e["active_voxels"] for e in entries),
            "file_bytes": sum(e["file_bytes"] for e in entries),
            "seconds": time.perf_counter() - started, "threads": threads,
            "peak_rss_bytes": _peak_rss_bytes(),
        },
    }
    common.write_json_atomic(os.path.join(out_dir, "index.json"), index, indent=1)
    if progress is not None:
        progress(1.0, f"{total} clouds baked")
    return index


def _group_digest(hashes, voxel):
    import hashlib
    text = json.dumps({"parts": sorted(hashes), "voxel_size_m": voxel}, sort_keys=True)
    return hashlib.sha256(text.encode("ascii")).hexdigest()
