"""Realism of a baked cloud field, measured from its grids against published observations.

Everything starts from the cloud mask seen from below: the columns whose vertical optical
depth reaches τ ≥ 0.03 (:mod:`.columns`), rasterised over the field's region on a square
lattice of cell ``cell_m`` (each cell takes τ of the voxel column at its centre, summed over
the clouds that cover it, so layers add).

* **Coverage**: cloudy cells / cells of the region.
* **Clouds**: the 4-connected components of the mask (:func:`scipy.ndimage.label`); area
  A = cells·cell², perimeter P = exposed cell edges·cell; size l = √A.
* **Area–perimeter fractal dimension** D: the least-squares slope of log P against log A is
  D/2 (Lovejoy 1982, "Area-perimeter relation for rain and cloud areas", Science 216,
  185–187: D ≈ 1.35 for clouds from 1 to 10⁶ km²).  Only clouds of at least
  ``min_cells`` cells (their perimeter is more than the pixels' staircase) that do not touch
  the edge of the region count.  Perimeters on a lattice are longer than the true ones by a
  constant factor for a given shape, which moves log P and not the slope.
* **Size distribution exponent**: the maximum-likelihood b of n(l) ∝ l^−b truncated to
  [l_min, l_max] (the generator's range), over the clouds within it:
  maximise Σ log(l^−b / Z(b)) with Z(b) = ∫ l^−b dl over the range (Clauset, Shalizi &
  Newman 2009, SIAM Review 51, 661–703, §3, for the untruncated case); its standard
  error is 1/√(n·Var_b[ln l]) from the Fisher information.
* **Per type**: σt of the cloud body (voxels > 0, km⁻¹; quartiles), vertical τ over each
  cloud's cloudy columns (its median and its mean, the mean being what a satellite pixel
  that holds the cloud retrieves; the type's value is the median over its clouds),
  geometric thickness (top − base of the cloud), depth over l = √A, and the flatness of the
  base (std of the lowest voxel over the inner columns, in voxels).
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass

import numpy as np

from . import cloud_types, columns
from .placement import log_power_integral


@dataclass
class MaskStatistics:
    coverage: float
    clouds: int
    areas_m2: np.ndarray
    perimeters_m: np.ndarray
    touches_edge: np.ndarray
    cell_m: float


def mask_statistics(mask: np.ndarray, cell_m: float) -> MaskStatistics:
    """Coverage and per-component area, perimeter and edge contact of a boolean mask."""
    from scipy import ndimage
    labels, count = ndimage.label(mask)
    areas = np.bincount(labels.ravel(), minlength=count + 1)[1:].astype(np.float64) * cell_m ** 2
    padded = np.pad(labels, 1)
    edges = np.zeros(count + 1)
    for axis in (0, 1):
        a = padded
        b = np.roll(padded, 1, axis=axis)
        boundary = a != b
        np.add.at(edges, a[boundary], 1.0)
        np.add.at(edges, b[boundary], 1.0)
    perimeters = edges[1:] * cell_m
    border = np.zeros(count + 1, dtype=bool)
    for side in (labels[0, :], labels[-1, :], labels[:, 0], labels[:, -1]):
        border[side] = True
    return MaskStatistics(coverage=float(mask.mean()) if mask.size else 0.0, clouds=int(count),
                          areas_m2=areas, perimeters_m=perimeters, touches_edge=border[1:], cell_m=cell_m)


def area_perimeter_dimension(stats: MaskStatistics, min_cells: int = 10):
    """(D, standard error, clouds used): twice the least-squares slope of log P on log A."""
    use = (~stats.touches_edge) & (stats.areas_m2 >= min_cells * stats.cell_m ** 2)
    n = int(np.count_nonzero(use))
    if n < 3:
        return float("nan"), float("nan"), n
    x = np.log(stats.areas_m2[use])
    y = np.log(stats.perimeters_m[use])
    slope, intercept = np.polyfit(x, y, 1)
    residual = y - (slope * x + intercept)
    se = math.sqrt(float(residual @ residual) / max(n - 2, 1) / float(((x - x.mean()) ** 2).sum()))
    return 2.0 * float(slope), 2.0 * se, n


def power_law_exponent(sizes_m, size_min_m: float, size_max_m: float):
    """(b, standard error, clouds used): maximum likelihood of n(l) ∝ l^−b on [lo, hi]."""
    from scipy.optimize import minimize_scalar
    sizes = np.asarray(sizes_m, dtype=np.float64)
    sizes = sizes[(sizes >= size_min_m) & (sizes <= size_max_m)]
    n = sizes.size
    if n < 5:
        return float("nan"), float("nan"), n
    mean_log = float(np.log(sizes).mean())

    def negative_log_likelihood(b):
        return n * (b * mean_log + log_power_integral(b, size_min_m, size_max_m))

    b = float(minimize_scalar(negative_log_likelihood, bounds=(0.05, 6.0), method="bounded",
                              options={"xatol": 1e-6}).x)
    # Fisher information per cloud = Var_b[ln l] under the fitted law (numerical quadrature).
    grid = np.geomspace(size_min_m, size_max_m, 4001)
    weight = grid ** (-b) * np.gradient(grid)
    weight /= weight.sum()
    ln = np.log(grid)
    variance = float((weight * ln ** 2).sum() - (weight * ln).sum() ** 2)
    return b, 1.0 / math.sqrt(n * variance), n


def read_index(out_dir: str) -> dict:
    with open(os.path.join(out_dir, "index.json"), encoding="utf-8") as handle:
        return json.load(handle)


def cloud_columns(out_dir: str, index: dict) -> dict:
    """{cloud name: Columns} of every baked cloud of a field bake."""
    return {e["name"]: columns.from_vdb(os.path.join(out_dir, e["file"])) for e in index["clouds"]}


def base_flatness_voxels(c: columns.Columns, inner_fraction=0.5) -> float:
    """Std (in voxels) of the lowest active voxel over the cloud's inner columns: those
    whose τ is above the median of its cloudy columns and, for a single cloud, within
    ``inner_fraction`` of the footprint's radius of its centroid (away from its rounded
    edge); ``inner_fraction`` None for a deck, whose thick columns are its cells' cores."""
    cloudy = c.mask & np.isfinite(c.base_m)
    if np.count_nonzero(cloudy) < 10:
        return float("nan")
    thick = cloudy & (c.tau >= np.median(c.tau[cloudy]))
    if inner_fraction is None:
        return float(np.std(c.base_m[thick]) / c.voxel_size_m)
    x, y = c.centres_m()
    x = np.broadcast_to(x, cloudy.shape)
    y = np.broadcast_to(y, cloudy.shape)
    cx, cy = x[cloudy].mean(), y[cloudy].mean()
    radius = math.sqrt(np.count_nonzero(cloudy) * c.voxel_size_m ** 2 / math.pi)
    inner = thick & (np.hypot(x - cx, y - cy) <= inner_fraction * radius)
    if np.count_nonzero(inner) < 5:
        return float("nan")
    return float(np.std(c.base_m[inner]) / c.voxel_size_m)


def field_realism(field, out_dir: str, cell_m: float, min_cells: int = 10) -> dict:
    """All the measurements of the module docstring for a field baked into ``out_dir``."""
    index = read_index(out_dir)
    per_cloud = cloud_columns(out_dir, index)
    lo, hi = field.spec.bounds_m
    tau, _, _ = columns.mosaic(per_cloud.values(), lo, hi, cell_m)
    stats = mask_statistics(tau >= columns.MASK_OPTICAL_DEPTH, cell_m)
    d, d_se, d_n = area_perimeter_dimension(stats, min_cells)
    result = {"coverage": stats.coverage, "components": stats.clouds, "fractal_dimension": d,
              "fractal_dimension_se": d_se, "fractal_dimension_clouds": d_n, "cell_m": cell_m}
    scattered = [n for n, _ in field.spec.types if n != "stratocumulus" and n != "altocumulus"]
    if len(field.spec.types) == 1 and scattered:
        size_lo, size_hi = field.spec.size_range_m(scattered[0])
        sizes = np.sqrt(stats.areas_m2[~stats.touches_edge])
        b, b_se, b_n = power_law_exponent(sizes, size_lo, size_hi)
        result.update(size_exponent=b, size_exponent_se=b_se, size_exponent_clouds=b_n)
    by_type = {}
    clouds = {c.name: c for c in field.clouds}
    for name, c in per_cloud.items():
        if c.tau.size == 0:
            continue
        kind = clouds[name].type
        t = by_type.setdefault(kind, {"sigma": [], "tau": [], "tau_mean": [], "thickness": [], "flatness": [],
                                      "depth_ratio": []})
        t["sigma"].append(c.sigma_values * 1e3)
        cloudy = c.mask
        if np.any(cloudy):
            t["tau"].append(float(np.median(c.tau[cloudy])))
            t["tau_mean"].append(float(np.mean(c.tau[cloudy])))
            t["thickness"].append(float(np.nanmax(c.top_m[cloudy]) - np.nanmin(c.base_m[cloudy]) + c.voxel_size_m))
            t["depth_ratio"].append(t["thickness"][-1] / math.sqrt(c.projected_area_m2()))
            deck = cloud_types.TYPES[kind].layout == "deck"
            t["flatness"].append(base_flatness_voxels(c, None if deck else 0.5))
    summary = {}
    for kind, t in by_type.items():
        sigma = np.concatenate(t["sigma"]) if t["sigma"] else np.zeros(0)
        summary[kind] = {
            "clouds": len(t["tau"]),
            "sigma_t_per_km_quartiles": [float(np.percentile(sigma, q)) for q in (25, 50, 75)] if sigma.size else None,
            "tau_median_range": [float(np.min(t["tau"])), float(np.max(t["tau"]))] if t["tau"] else None,
            "tau_median": float(np.median(t["tau"])) if t["tau"] else None,
            "tau_mean": float(np.median(t["tau_mean"])) if t["tau_mean"] else None,
            "tau_mean_range": [float(np.min(t["tau_mean"])), float(np.max(t["tau_mean"]))] if t["tau_mean"] else None,
            "thickness_m_range": [float(np.min(t["thickness"])), float(np.max(t["thickness"]))]
            if t["thickness"] else None,
            "depth_to_width_range": [float(np.min(t["depth_ratio"])), float(np.max(t["depth_ratio"]))]
            if t["depth_ratio"] else None,
            "base_flatness_voxels_median": float(np.nanmedian(t["flatness"]))
            if t["flatness"] and np.any(np.isfinite(t["flatness"])) else None,
        }
    result["types"] = summary
    return result
