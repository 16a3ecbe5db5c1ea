"""Shifts that keep neighbouring cloud volumes' boundary faces out of one plane.

Cycles wraps each Volume object in a mesh of its active voxel tiles and tracks which volumes a
ray is inside (its volume stack) by counting the boundary faces it crosses.  When two volumes
have a face in the same plane where they touch or overlap, a ray crosses both at the same
distance, and one of the two crossings can be lost (our reading of what was measured on cloud
fields, docs/NUMERICS.md, "Clouds: volume boundaries in Cycles"): the ray then marches a volume
it already left (up to the step cap, to the next surface, at no visible gain) or misses one it
entered (a hole with straight edges).  Cycles moves every volume by its own offset of at most 1 mm to
avoid that (Blender source, intern/cycles/scene/object.cpp, ``Object::adjust_volume_tfm``),
which float32 hit distances cannot resolve a few kilometres from the origin.  Every cloud this
add-on bakes sits on the lattice of its voxel size anchored at the world origin (vdb_io), so
two neighbours with the same voxel size, or sizes a power of two apart, share planes.

:func:`boundary_shifts` gives each volume a shift s (m, applied along x, y and z alike) such
that for every pair of neighbouring volumes whose lattices are commensurate (voxel sizes a
power of two apart, vmin the smaller) the planes stay apart by at least ``tolerance_m``:
``|(s_a − s_b) − k·vmin| ≥ tolerance_m`` for every integer k.  Shifts are multiples of
2·``tolerance_m`` chosen greedily, smallest first (a graph colouring of the neighbour graph), so
a volume with no neighbour is not moved and the shifts stay a few decimetres: far below a voxel,
the bake's own resolution.  Neighbours are volumes whose boxes, grown by ``pad_voxels`` voxels
(the tiles Cycles adds around the active voxels), touch or overlap.

Measured on the cumulus-field preview (docs/BENCHMARKS.md, "Cloud fields"): the render's CPU
time halves, and the straight-edged bright patches in the stratocumulus deck go.

Imports NumPy only.
"""
import math

import numpy as np

TOLERANCE_M = 0.1
"""Least distance (m) kept between two neighbours' boundary planes: 25 float32 units at 50 km."""
PAD_VOXELS = 4.0


def _commensurate(va, vb):
    """Whether voxel sizes ``va`` and ``vb`` are a power of two apart (their lattices share
    planes when their origins agree)."""
    ratio = math.log2(max(va, vb) / min(va, vb))
    return abs(ratio - round(ratio)) < 1e-6


def _neighbours(lo, hi):
    """Pairs (i, j), i < j, of boxes that touch or overlap, by a sweep along x."""
    order = np.argsort(lo[:, 0], kind="stable")
    pairs = []
    for position, i in enumerate(order):
        for j in order[position + 1:]:
            if lo[j, 0] > hi[i, 0]:
                break
            if np.all(lo[j] <= hi[i]) and np.all(lo[i] <= hi[j]):
                pairs.append((min(i, j), max(i, j)))
    return pairs


def boundary_shifts(bounds_min_m, bounds_max_m, voxel_m, *, pad_voxels=PAD_VOXELS, tolerance_m=TOLERANCE_M):
    """Per-volume shifts in metres (module docstring) for boxes ``bounds_min_m``/``bounds_max_m``
    (n × 3, m) of voxel sizes ``voxel_m`` (n, m); deterministic, in the order given."""
    lo = np.asarray(bounds_min_m, dtype=np.float64).reshape(-1, 3)
    hi = np.asarray(bounds_max_m, dtype=np.float64).reshape(-1, 3)
    voxel = np.asarray(voxel_m, dtype=np.float64).reshape(-1)
    if not (len(lo) == len(hi) == len(voxel)):
        raise ValueError(f"bounds_min_m, bounds_max_m, voxel_m: {len(lo)}, {len(hi)} and {len(voxel)} volumes")
    if len(voxel) and not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(np.isfinite(voxel))
                           and np.all(voxel > 0.0) and np.all(hi >= lo)):
        raise ValueError("bounds_min_m, bounds_max_m, voxel_m: must be finite boxes with positive voxels")
    if not tolerance_m > 0.0:
        raise ValueError(f"tolerance_m: must be positive, got {tolerance_m}")
    grow = (pad_voxels * voxel + tolerance_m)[:, None]
    earlier = [[] for _ in range(len(voxel))]
    for i, j in _neighbours(lo - grow, hi + grow):
        if _commensurate(voxel[i], voxel[j]):
            earlier[j].append(i)
    shifts = np.zeros(len(voxel))
    for j in range(len(voxel)):
        best, best_gap = 0.0, -1.0
        for step in range(4 * (len(earlier[j]) + 1)):      # enough unless voxels are below 4·tolerance
            s = 2.0 * tolerance_m * step
            gap = math.inf
            for i in earlier[j]:
                vmin = min(voxel[i], voxel[j])
                d = (s - shifts[i]) / vmin
                gap = min(gap, abs(d - round(d)) * vmin)
            if gap >= tolerance_m:
                best = s
                break
            if gap > best_gap:
                best, best_gap = s, gap
        shifts[j] = best
    return shifts
