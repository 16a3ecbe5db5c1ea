"""A time-lapse's skies: the key frames of :mod:`kernels.sky_reuse` baked, checked against each other, refined.

:class:`SkySequence` takes per-frame Sun elevations, azimuths and reuse budgets and a bake
function; it bakes the model's key frames, measures the model's error from the bakes
themselves (:func:`sky_difference`), adds keys where the model was too optimistic, and
serves every frame's sky (:meth:`SkySequence.frame_image`, the arithmetic in :func:`interpolate_keys`,
so a process that holds only a frame's two keys computes the same pixels).  No bpy here.
"""
import math
import time

import numpy as np

from . import sky_reuse


def sky_difference(image, reference, elevation_deg, count=1500, seed=0):
    """Max relative luminance error of ``image`` against ``reference`` (both baked for the Sun at
    azimuth 0), at ``count`` upper-hemisphere directions off the pixel centres
    (:func:`kernels.quality_model.reference_pixels`, bilinear lookups as Cycles does)."""
    from . import quality_model
    from .sky import geometry

    height, width = np.asarray(reference).shape[:2]
    sun = geometry.sun_direction(elevation_deg, 0.0)
    rows, cols = quality_model.reference_pixels(count, sun, seed=seed, width=width, height=height)
    directions = quality_model.pixel_directions(rows, cols, width=width, height=height)
    directions = directions + np.random.default_rng(seed + 1).normal(size=directions.shape) * (0.5 * np.pi / height)
    directions[:, 2] = np.abs(directions[:, 2])
    directions /= np.linalg.norm(directions, axis=1)[:, None]
    got = quality_model.sample_equirect_bilinear(image, directions)
    ref = quality_model.sample_equirect_bilinear(reference, directions)
    return float(quality_model.relative_luminance_error(got, ref).max())


def with_log(image):
    """(image, log image with −inf where ≤ 0), both float32: what :func:`interpolate_keys` needs of a key."""
    image = np.asarray(image, dtype=np.float32)
    with np.errstate(divide="ignore", invalid="ignore"):
        return image, np.where(image > 0, np.log(image), -np.inf).astype(np.float32)


def interpolate_keys(first, second, t):
    """The frame image at weight ``t`` toward ``second`` between two keys given as :func:`with_log` pairs.

    The same as :func:`kernels.sky_reuse.interpolate_images` (geometric, linear where either key is ≤ 0),
    with each key's logarithm taken once for all the frames between them.
    """
    (first, log_first), (second, log_second) = first, second
    t = np.float32(t)
    both = np.isfinite(log_first) & np.isfinite(log_second)
    with np.errstate(invalid="ignore"):
        geometric = np.exp((np.float32(1) - t) * log_first + t * log_second)
    return np.where(both, geometric, (np.float32(1) - t) * first + t * second).astype(np.float32)


class SkySequence:
    """The skies of a time-lapse: the model's key frames baked, checked against each other, refined.

    ``bake(elevation_deg)`` → equirect image (H, W, 3) baked for the Sun at that elevation and
    azimuth 0 (every frame rotates it to its own azimuth, :func:`rotation_z_rad`).  The model
    (the measured C(e), :func:`initial_keys`) proposes the keys; then the bakes check the model
    for free: with three consecutive keys k₀, k₁, k₂ the interpolation of k₀ and k₂ at k₁ is
    compared with the bake at k₁ (:func:`sky_difference`), and observed/predicted is the
    ratio by which the model is wrong here (another atmosphere than the one measured, say).
    Every interval whose frames would exceed their budget with that ratio gets its worst frame
    baked as a new key; an interval with no neighbouring triple gets its worst frame baked (a
    check) unless the model predicts zero error.  Repeats until nothing changes.
    ``max_bakes`` refuses, before any bake, a plan that would need more (memory, time).
    ``prefetch(elevations_deg)``, if given, hears before each round of bakes every elevation that
    round will ask ``bake`` for, so the bakes can run in parallel (a cluster's workers).
    """

    def __init__(self, elevations_deg, azimuths_deg, budgets, bake, curvatures=None, max_bakes=None,
                 prefetch=None):
        self.e, self.a, self.b = sky_reuse.check_inputs(elevations_deg, azimuths_deg, budgets)
        self.curv = sky_reuse.load_curvatures() if curvatures is None and np.any(self.b > 0) else curvatures
        self._bake = bake
        self._prefetch = prefetch
        self.images = {}
        self._log_cache = {}
        self.bake_seconds = 0.0
        self.checks = {}
        keys = sky_reuse.initial_keys(self.e, self.b, self.curv)
        distinct = len({sky_reuse.elevation_key(self.e[k]) for k in keys})
        if max_bakes is not None and distinct > max_bakes:
            raise ValueError(f"frames: the time-lapse needs {distinct} sky bakes, more than the limit of "
                             f"{max_bakes}; raise the sky tolerance or use fewer frames")
        self.initial_keys = list(keys)
        self.max_bakes = max_bakes
        self.keys = self._refine(keys)
        self.frames = sky_reuse.frame_plans(self.e, self.a, self.b, self.keys, self.curv, self.ratios)

    def image_for(self, index):
        key = sky_reuse.elevation_key(self.e[index])
        if key not in self.images:
            start = time.perf_counter()
            self.images[key] = np.asarray(self._bake(float(self.e[index])), dtype=np.float32)
            self.bake_seconds += time.perf_counter() - start
        return self.images[key]

    def _check(self, k0, k1, k2):
        """Observed and predicted error of interpolating keys k0, k2 at k1 (None if not a bracket)."""
        e = self.e
        if self.curv is None or not (min(e[k0], e[k2]) < e[k1] < max(e[k0], e[k2])):
            return None      # no budget anywhere (tolerance 0): nothing is interpolated, nothing to check
        if (k0, k1, k2) not in self.checks:
            t = (e[k1] - e[k0]) / (e[k2] - e[k0])
            observed = sky_difference(sky_reuse.interpolate_images(self.image_for(k0), self.image_for(k2), t),
                                      self.image_for(k1), e[k1], seed=k1)
            model = sky_reuse.Model(e, self.b, self.curv)
            self.checks[(k0, k1, k2)] = (observed, model.predicted(k0, k2, k1))
        return self.checks[(k0, k1, k2)]

    def _refine(self, keys):
        model = sky_reuse.Model(self.e, self.b, self.curv)
        runs = sky_reuse.daylight_runs(self.e)
        keys = sorted(set(keys))
        while True:
            missing = list(dict.fromkeys(sky_reuse.elevation_key(self.e[k]) for k in keys))
            missing = [key for key in missing if key not in self.images]
            if self._prefetch is not None and missing:
                self._prefetch(missing)
            for k in keys:
                self.image_for(k)
            self.ratios = {}
            added = []
            for first, last in runs:
                run = [k for k in keys if first <= k <= last]
                node_ratio = {}
                for k0, k1, k2 in zip(run, run[1:], run[2:]):
                    check = self._check(k0, k1, k2)
                    if check is None:
                        continue
                    observed, predicted = check
                    ratio = observed / predicted if predicted > 0 else (math.inf if observed > 0 else 0.0)
                    for k in (k0, k1, k2):
                        node_ratio[k] = max(node_ratio.get(k, 0.0), ratio)
                for i, j in zip(run, run[1:]):
                    interior = [m for m in range(i + 1, j) if self.e[m] != self.e[i] and self.e[m] != self.e[j]]
                    if not interior:
                        continue
                    known = [node_ratio[k] for k in (i, j) if k in node_ratio]
                    ratio = max(known) if known else None
                    self.ratios[(i, j)] = 1.0 if ratio is None else max(1.0, ratio)
                    excess = [(max(1.0, ratio or 1.0) * model.predicted(i, j, m) / max(self.b[m], 1e-300), m)
                              for m in interior]
                    worst, m = max(excess)
                    if worst > 1.0 or (ratio is None and worst > 0.0):
                        added.append(m)
            if not added:
                return keys
            keys = sorted(set(keys) | set(added))
            distinct = len({sky_reuse.elevation_key(self.e[k]) for k in keys})
            if self.max_bakes is not None and distinct > self.max_bakes:
                raise ValueError(f"frames: the time-lapse needs more than {self.max_bakes} sky bakes "
                                 f"(the bakes showed the model too optimistic); raise the sky tolerance")

    def frame_image(self, index):
        """The sky image of frame ``index`` (azimuth 0; None at night)."""
        frame = self.frames[index]
        if frame.kind == "night":
            return None
        if frame.kind in ("bake", "reuse"):
            return self.images[frame.bakes[0]]
        return interpolate_keys(self._logs(frame.bakes[0]), self._logs(frame.bakes[1]), frame.t)

    def _logs(self, key):
        """:func:`with_log` of a baked elevation, the log computed once."""
        if key not in self._log_cache:
            self._log_cache[key] = with_log(self.images[key])
        return self._log_cache[key]
