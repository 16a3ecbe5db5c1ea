"""kernels.clouds.separation: neighbouring volumes' boundary planes kept apart.

Checked by brute force, independently of the module's modular arithmetic: every boundary plane
a volume can have (each voxel plane of its lattice, shifted) is enumerated inside the region two
neighbours share, and the nearest plane of the other volume measured.
"""
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from kernels.clouds import separation

VOXELS = [2.0, 2.0 * math.sqrt(2.0), 4.0, 8.0, 8.0 * math.sqrt(2.0), 16.0, 32.0]


def _plane_gap(lo, hi, voxel_a, shift_a, voxel_b, shift_b):
    """Least distance between a lattice plane of A and one of B inside [lo, hi] (m)."""
    first = math.floor((lo - shift_a) / voxel_a)
    planes_a = (np.arange(first, first + (hi - lo) / voxel_a + 2) * voxel_a) + shift_a
    nearest_b = np.round((planes_a - shift_b) / voxel_b) * voxel_b + shift_b
    return float(np.abs(planes_a - nearest_b).min())


def _boxes(draw_cells, voxels, offset_m):
    lo, hi, vox = [], [], []
    for (i, j, k, sx, sy, sz), v in zip(draw_cells, voxels):
        start = np.array([i, j, k], float) * v + offset_m
        lo.append(start)
        hi.append(start + np.array([sx, sy, sz], float) * v)
        vox.append(v)
    return np.array(lo), np.array(hi), np.array(vox)


cells = st.tuples(st.integers(0, 40), st.integers(0, 40), st.integers(0, 4),
                  st.integers(4, 40), st.integers(4, 40), st.integers(4, 20))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(cells, st.sampled_from(VOXELS)), min_size=2, max_size=25),
       st.sampled_from([0.0, 20000.0, -35000.0]))
def test_neighbours_on_one_lattice_keep_their_planes_apart(drawn, offset_m):
    """Boxes on the lattices of their voxel sizes (as the bakes make them), anywhere up to 35 km
    from the origin: after the shifts, every pair that touches or overlaps and whose lattices
    are commensurate has no two boundary planes closer than the tolerance."""
    lo, hi, voxel = _boxes([c for c, _ in drawn], [v for _, v in drawn], offset_m)
    shifts = separation.boundary_shifts(lo, hi, voxel)
    tol = separation.TOLERANCE_M
    for a in range(len(voxel)):
        for b in range(a + 1, len(voxel)):
            # Cycles' tiles around the active voxels: each box grown by its padding.
            ga = separation.PAD_VOXELS * voxel[a] + separation.TOLERANCE_M
            gb = separation.PAD_VOXELS * voxel[b] + separation.TOLERANCE_M
            if not (np.all(lo[a] - ga <= hi[b] + gb) and np.all(lo[b] - gb <= hi[a] + ga)):
                continue
            ratio = math.log2(max(voxel[a], voxel[b]) / min(voxel[a], voxel[b]))
            if abs(ratio - round(ratio)) > 1e-6:
                continue                  # incommensurate lattices: no shared planes to keep apart
            for axis in range(3):
                region = (max(lo[a][axis] - ga, lo[b][axis] - gb), min(hi[a][axis] + ga, hi[b][axis] + gb))
                gap = _plane_gap(*region, voxel[a], shifts[a], voxel[b], shifts[b])
                assert gap >= tol - 1e-9, (a, b, axis, gap, shifts[a], shifts[b])


def test_a_lone_volume_is_not_moved_and_a_field_moves_by_decimetres():
    rng = np.random.default_rng(3)
    # 300 clouds of 8 m voxels, 0.5-2 km wide, packed into 10 km: many neighbours each.
    size = rng.integers(60, 250, size=(300, 3)) * 8.0
    lo = rng.integers(0, 1250, size=(300, 3)) * 8.0
    lo[:, 2] = 1000.0
    hi = lo + size
    voxel = np.full(300, 8.0)
    shifts = separation.boundary_shifts(np.vstack([lo, [[1e5, 1e5, 0.0]]]),
                                        np.vstack([hi, [[1e5 + 800, 1e5 + 800, 800.0]]]),
                                        np.append(voxel, 8.0))
    assert shifts[-1] == 0.0
    assert shifts.max() <= 0.5 * 8.0, "the shifts must stay well below a voxel"
    assert np.array_equal(shifts, separation.boundary_shifts(np.vstack([lo, [[1e5, 1e5, 0.0]]]),
                                                             np.vstack([hi, [[1e5 + 800, 1e5 + 800, 800.0]]]),
                                                             np.append(voxel, 8.0)))


@pytest.mark.parametrize("lo, hi, voxel, field", [
    ([[0, 0, 0]], [[1, 1, 1]], [0.0], "voxel_m"),
    ([[0, 0, 0]], [[1, 1, np.nan]], [1.0], "bounds_min_m"),
    ([[0, 0, 0]], [[-1, 1, 1]], [1.0], "bounds_min_m"),
    ([[0, 0, 0], [1, 1, 1]], [[1, 1, 1]], [1.0], "bounds_min_m"),
])
def test_bad_boxes_are_refused_naming_the_field(lo, hi, voxel, field):
    with pytest.raises(ValueError, match=field):
        separation.boundary_shifts(lo, hi, voxel)
