"""Scattered layers of a cloud field: power-law sizes, clusters, spacing without overlaps,
clustering, and the freely overlapping thin ice of cirrus.

**Sizes.**  l = √(projected area) is drawn from the truncated power law n(l) ∝ l^−b on
[l_min, l_max], b = 1.7 by default (Neggers, Jonker & Siebesma 2003, J. Atmos. Sci. 60,
1060–1074), by inverting its distribution function:
l = (l_min^(1−b) + u·(l_max^(1−b) − l_min^(1−b)))^(1/(1−b)) (l = l_min·(l_max/l_min)^u for
b = 1).  A type's share c_t·A of the region takes N = round(c_t·A / E[l²]) clouds, E[l²] =
∫ l^(2−b) dl / ∫ l^−b dl over the range, and their u are stratified: one in each of the N
equal-probability strata, u_i = (i + v_i)/N in a random order (:func:`power_law_sizes`);
their area is within a few per cent of c_t·A.  Where N is 0 (a small region, or what drops
left), independent draws follow while each brings the area closer to c_t·A.
Each size is still a draw from the law, but the field's sizes follow it to within 1/N in
distribution: the maximum-likelihood b of the sizes drawn is within 0.01 of b in every seed
of the 20 km benchmark field, where N ≈ 235 independent draws would scatter by their Fisher
error, 0.10.  Each cloud is a cluster measured and scaled to cover exactly l²
(:func:`.clusters.measured_cluster`), so the cluster, which is seen from below as one cloud,
is the unit whose size follows the law.

**Spacing.**  Largest first, each cloud gets up to :data:`PLACEMENT_TRIES` random positions
whose exclusion disc (radius ``spacing`` × the cluster's measured footprint radius, so 1
means the footprints may touch but not overlap) lies inside the region and meets no earlier
disc of its layer; a cloud that finds no room is dropped and replaced by new draws from the
same distribution, until the area is reached.  If the region jams first, the spec is refused
with the coverage that can be reached.  Random sequential placement of discs jams near 55 %
of the plane for equal discs (Feder 1980, J. Theor. Biol. 87, 237–254), more for mixed sizes.
**Clustering** κ_c ∈ [0, 1]: that share of the candidate positions is drawn around cluster
centres (a Thomas process: Gaussian offsets of σ = ``cluster_radius_m`` about centres spaced
4σ apart on average), the rest uniformly.

**Overlapping types** (``may_overlap``: cirrus).  Independent positions are a Boolean model,
which covers 1 − exp(−Σa/A), so 1.3 × Σa = −ln(1 − c)·A is drawn over the region grown by the
largest footprint (the edges as densely covered as the middle), on stratified positions (one
per cell of a jittered grid, so few large clouds scatter the coverage less).  Thin clouds add
their τ where they overlap, so the union's τ ≥ 0.03 mask is larger than the union of their
own masks: it is measured (their measured columns moved into place on a coarse mosaic) and
clouds are left out, last placed first, down to the coverage asked for.
"""
from __future__ import annotations

import concurrent.futures
import dataclasses
import math

import numpy as np

from .. import _native
from . import cloud_types, columns
from .clusters import FieldCloud, calibrate, cloud_seed, measured_cluster, reference_width, species_of

PLACEMENT_TRIES = 200
REFILL_FAILURES = 400
"""Consecutive failed clouds after which a placement counts as jammed."""
MAX_CLOUDS = 20000
"""More clouds than this in one field is refused (the bake and the scene would not cope)."""
OVERLAP_DRAW_SURPLUS = 1.3
"""Overlapping types draw this many times the Boolean model's area, then leave clouds out
down to the measured coverage (they can only be removed, not added, after the measurement)."""
BASE_JITTER_M = 25.0
"""Cloud bases of one type scatter uniformly by ± this about the layer's base (a field's
cumulus share one condensation level)."""


def power_law_sizes(rng, count: int, size_min_m: float, size_max_m: float, exponent: float,
                    stratified: bool = False) -> np.ndarray:
    """``count`` sizes from n(l) ∝ l^−b on [l_min, l_max] (inverse distribution function).

    ``stratified``: one draw in each of ``count`` equal-probability strata, u_i = (i + v_i)/count
    with v_i ~ U(0, 1), in a random order (stratified sampling, Cochran 1977, *Sampling
    Techniques*, 3rd ed., ch. 5; McKay, Beckman & Conover 1979, Technometrics 21, 239–245, for
    one variable): every draw is still from the law, but the sample's distribution function
    is within 1/count of the law's everywhere, so the sizes of one field follow it far more
    closely than independent draws (whose maximum-likelihood b scatters by its Fisher error)."""
    if stratified:
        u = (rng.permutation(count) + rng.random(count)) / max(count, 1)
    else:
        u = rng.random(count)
    if size_min_m == size_max_m:
        return np.full(count, size_min_m)
    if abs(exponent - 1.0) < 1e-12:
        return size_min_m * (size_max_m / size_min_m) ** u
    a = size_min_m ** (1.0 - exponent)
    c = size_max_m ** (1.0 - exponent)
    return (a + u * (c - a)) ** (1.0 / (1.0 - exponent))


def log_power_integral(exponent: float, size_min_m: float, size_max_m: float) -> float:
    """log ∫ l^−b dl over [l_min, l_max] (l_min < l_max)."""
    if abs(exponent - 1.0) < 1e-9:
        return math.log(math.log(size_max_m / size_min_m))
    return math.log(abs((size_max_m ** (1.0 - exponent) - size_min_m ** (1.0 - exponent)) / (1.0 - exponent)))


def power_law_mean_area_m2(size_min_m: float, size_max_m: float, exponent: float) -> float:
    """E[l²] under n(l) ∝ l^−b on [l_min, l_max]: ∫ l^(2−b) dl / ∫ l^−b dl."""
    if size_min_m == size_max_m:
        return size_min_m ** 2
    return math.exp(log_power_integral(exponent - 2.0, size_min_m, size_max_m)
                    - log_power_integral(exponent, size_min_m, size_max_m))


class _DiscGrid:
    """Exclusion discs of one layer in a uniform hash grid (fast overlap queries)."""

    def __init__(self, cell_m: float):
        self.cell = cell_m
        self.buckets = {}
        self.max_radius = 0.0

    def _key(self, x, y):
        return int(math.floor(x / self.cell)), int(math.floor(y / self.cell))

    def free(self, x, y, r) -> bool:
        reach = r + self.max_radius
        span = int(math.ceil(reach / self.cell))
        kx, ky = self._key(x, y)
        for i in range(kx - span, kx + span + 1):
            for j in range(ky - span, ky + span + 1):
                for (ox, oy, orad) in self.buckets.get((i, j), ()):
                    if (x - ox) ** 2 + (y - oy) ** 2 < (r + orad) ** 2:
                        return False
        return True

    def add(self, x, y, r):
        self.buckets.setdefault(self._key(x, y), []).append((x, y, r))
        self.max_radius = max(self.max_radius, r)


def _candidate(rng, spec, radius: float, clusters):
    (x0, y0), (x1, y1) = spec.bounds_m
    if clusters is not None and rng.random() < spec.clustering:
        cx, cy = clusters[rng.integers(len(clusters))]
        x, y = rng.normal(cx, spec.cluster_radius_m), rng.normal(cy, spec.cluster_radius_m)
        if not (x0 + radius <= x <= x1 - radius and y0 + radius <= y <= y1 - radius):
            return None
        return x, y
    return rng.uniform(x0 + radius, x1 - radius), rng.uniform(y0 + radius, y1 - radius)


def scattered_layer(spec, layer_names, targets, rng, start_index):
    """Clouds of one scattered layer (module docstring, "Sizes", "Clusters", "Spacing")."""
    tilt = spec.shear_tilt_deg
    (x0, y0), (x1, y1) = spec.bounds_m
    half_min = 0.5 * min(spec.region_size_m)
    calibrations = {}
    for name in layer_names:
        for member in cloud_types.members(name):
            calibrations[member] = calibrate(member, reference_width(name, spec), tilt)
    # Types that may overlap (thin ice) are a Boolean model: independent positions cover
    # 1 − exp(−Σa/A), so they need Σa = −ln(1 − c)·A, drawn over the region grown by the
    # largest footprint so that the edges are covered as densely as the middle.
    overlapping = any(cloud_types.TYPES[m].may_overlap for n in layer_names for m in cloud_types.members(n))
    grow = 0.0
    if overlapping:
        grow = max(calibrations[m].radius * spec.size_range_m(n)[1] / math.sqrt(calibrations[m].kappa)
                   for n in layer_names for m in cloud_types.members(n))
        window = (spec.region_size_m[0] + 2 * grow) * (spec.region_size_m[1] + 2 * grow)
        area_left = {name: OVERLAP_DRAW_SURPLUS * -math.log(max(1e-9, 1.0 - min(targets[name], 0.999))) * window
                     for name in layer_names}
    else:
        area_left = {name: targets[name] * spec.area_m2 for name in layer_names}
    clusters = None
    if spec.clustering > 0.0:
        spacing = 4.0 * spec.cluster_radius_m
        count = max(1, int(round(spec.area_m2 / spacing ** 2)))
        clusters = [(rng.uniform(x0, x1), rng.uniform(y0, y1)) for _ in range(count)]
    drawn_count = [0]

    def draw(name, need_area):
        """Stratified sizes (:func:`power_law_sizes`) whose expected area is ``need_area``,
        N = round(need_area / E[l²]) of them; where N is 0 (under half a mean cloud: a small
        region, or what is left after drops), independent ones while each brings the total
        closer to ``need_area``.  (After N > 0 strata no more are added: that rule takes
        the clouds that fit, the small ones, and would steepen the sizes.)"""
        lo, hi = spec.size_range_m(name)

        def refuse_over(clouds):      # before the sizes are drawn, and after the independent ones
            if clouds > MAX_CLOUDS:
                raise ValueError(f"coverage: {spec.coverage:g} of this region needs more than {MAX_CLOUDS} "
                                 f"clouds of {name}; raise size_min_m or lower the coverage")
        count = int(round(need_area / power_law_mean_area_m2(lo, hi, spec.size_exponent)))
        refuse_over(drawn_count[0] + count)
        sizes = list(power_law_sizes(rng, count, lo, hi, spec.size_exponent, stratified=True))
        total = float(np.sum(np.square(sizes)))
        while count == 0 and total < need_area:
            size = float(power_law_sizes(rng, 1, lo, hi, spec.size_exponent)[0])
            if total + size * size - need_area > need_area - total:
                break
            sizes.append(size)
            total += size * size
        refuse_over(drawn_count[0] + len(sizes))
        drawn = [(float(size), name, cloud_seed(spec.seed, 500000 + drawn_count[0] + k)) for k, size in enumerate(sizes)]
        drawn_count[0] += len(drawn)
        return drawn, total

    measured_clusters = {}

    def measure(items):
        """The clusters of ``items`` measured on two threads (the C kernel releases the GIL)."""
        todo = [item for item in items if item[2] not in measured_clusters]

        def one(item):
            size, name, cluster_seed = item
            return cluster_seed, measured_cluster(name, size, spec, calibrations, cluster_seed,
                                                   species_of(name, size))
        if len(todo) > 1:
            with concurrent.futures.ThreadPoolExecutor(max_workers=_native.thread_count()) as pool:
                measured_clusters.update(pool.map(one, todo))
        else:
            measured_clusters.update(map(one, todo))

    queue = []

    def refill(largest_first):
        """Draw the area each type still lacks (clouds dropped or not yet drawn) into the queue."""
        for field_name in layer_names:
            if area_left[field_name] > 0.005 * spec.area_m2:
                more, total = draw(field_name, area_left[field_name])
                area_left[field_name] -= total
                queue.extend(sorted(more, key=lambda item: -item[0]) if largest_first else more)
        measure(queue)

    for name in layer_names:
        drawn, total = draw(name, area_left[name])
        queue.extend(drawn)
        area_left[name] -= total
    queue.sort(key=lambda item: -item[0])
    measure(queue)
    grid = None
    placed, dropped, failures = [], 0, 0
    footprints = []
    index = start_index
    while queue:
        size, name, cluster_seed = queue.pop(0)
        unit, scale, footprint, parts, measured = measured_clusters.pop(cluster_seed)
        radius = spec.spacing * footprint
        if overlapping:
            placed.append((None, size, name, parts, unit, scale, index, cluster_seed))
            footprints.append(measured)
            index += 1
            if not queue:
                refill(largest_first=False)
            continue
        if radius > half_min:
            raise ValueError(f"size_max_m: a {size:g} m {species_of(name, size)} cluster is {2 * radius:g} m "
                             f"across and does not fit the {min(spec.region_size_m):g} m region")
        if grid is None:
            grid = _DiscGrid(max(1.0, 2.0 * radius))
        position = None
        for _ in range(PLACEMENT_TRIES):
            candidate = _candidate(rng, spec, radius, clusters)
            if candidate is not None and grid.free(candidate[0], candidate[1], radius):
                position = candidate
                break
        if position is None:
            dropped += 1
            failures += 1
            area_left[name] += size * size   # redrawn (stratified over what is left) by refill
            if failures > REFILL_FAILURES:
                break
        else:
            failures = 0
            grid.add(position[0], position[1], radius)
            placed.append((position, size, name, parts, unit, scale, index, cluster_seed))
            index += 1
        if not queue:
            refill(largest_first=True)
    if overlapping and placed:
        # Stratified positions (one per cell of a jittered grid over the grown window, in a
        # random order): independent of each other like a Boolean model, with less
        # scatter of the coverage than uniform ones when the clouds are few and large.
        side = int(math.ceil(math.sqrt(len(placed))))
        cells = rng.permutation(side * side)[:len(placed)]
        width_x = (x1 - x0 + 2 * grow) / side
        width_y = (y1 - y0 + 2 * grow) / side
        placed = [((x0 - grow + (c % side + rng.random()) * width_x, y0 - grow + (c // side + rng.random()) * width_y),)
                  + item[1:] for item, c in zip(placed, cells)]
        # Overlapping thin clouds add their τ, so the union's τ ≥ 0.03 mask is larger than
        # the union of their own masks: measure it (their measured columns, moved into
        # place, on a coarse mosaic) and leave out clouds, last placed first, down to the
        # coverage asked for.
        shifted = [f.shifted(item[0][0], item[0][1]) for f, item in zip(footprints, placed)]
        cell = max(float(np.median([f.voxel_size_m for f in shifted])), max(spec.region_size_m) / 400.0)
        tau, _, _ = columns.mosaic(shifted, (x0, y0), (x1, y1), cell)
        goal = 1.0 - math.prod(1.0 - targets[n] for n in layer_names)
        while len(placed) > 1 and float((tau >= columns.MASK_OPTICAL_DEPTH).mean()) > goal + 0.005:
            last, _ = columns.mosaic([shifted.pop()], (x0, y0), (x1, y1), cell), placed.pop()
            tau = tau - last[0]
            dropped += 1
        measured_coverage = float((tau >= columns.MASK_OPTICAL_DEPTH).mean())
    clouds = []
    for (x, y), size, name, parts, unit, scale, idx, noise_seed in placed:
        base = spec.base_altitude_m(name) + rng.uniform(-BASE_JITTER_M, BASE_JITTER_M)
        description = unit.placed(center_m=(x, y, base), size_m=scale)
        species, width = parts[0][0], parts[0][4] * scale
        description = dataclasses.replace(description, name=f"{species} {idx:04d}")
        clouds.append(FieldCloud(name=f"cloud-{idx:04d}", type=species, description=description,
                                 seed=noise_seed, size_m=size, width_m=width,
                                 base_center_m=(x, y, base), rotation_z_rad=parts[0][5] % (2.0 * math.pi),
                                 layer=cloud_types.TYPES[species].layer))
    if overlapping:
        total_target = sum(targets[n] for n in layer_names) or 1.0
        reached = {n: (measured_coverage if placed else 0.0) * targets[n] / total_target for n in layer_names}
    else:
        reached = {name: targets[name] - max(0.0, area_left[name]) / spec.area_m2 for name in layer_names}
    for name in layer_names:
        if targets[name] - reached[name] > 0.01:
            if overlapping:
                raise ValueError(f"coverage: {spec.coverage:g} is not reached by {name}: {reached[name]:.3f} of "
                                 f"its {targets[name]:.3f}; lower the coverage or raise size_max_m")
            raise ValueError(f"coverage: {spec.coverage:g} cannot be reached without overlaps: {name} "
                             f"reached {reached[name]:.3f} of its {targets[name]:.3f}; lower the coverage "
                             f"or size_max_m, or lower spacing ({spec.spacing:g})")
    return clouds, {name: {"coverage_target": targets[name], "coverage_expected": reached[name],
                           "clouds": sum(1 for c in placed if c[2] == name), "dropped": dropped}
                    for name in layer_names}
