"""What one cloud of a field is: a type's preset, placed, with its adiabatic profile and the
field's shear, grown into a cluster whose measured footprint is the size asked for.

* :func:`type_description` — the preset of a type (:mod:`.cloud_types`) placed by its base
  centre at a width; adiabatic types get σt ∝ (z − z_b)^(2/3) over their whole depth (the
  height profile's ramp becomes the cloud's depth and σt_max the type's top value);
* :func:`sheared` — wind shear, a tilt of each cloud with height: every element centre
  moves by tan(tilt)·(z − z_base) toward the shear azimuth (clockwise from north = +Y, like
  the sun's); the base stays where it was and the noise is not sheared;
* :func:`calibrate` — a type's footprint measured once per process (:mod:`.columns` at
  1/48 of the width, three seeds): κ = projected area / width², the footprint radius, the
  depth;
* :func:`cluster_parts` — **clusters.**  A single preset scaled to every size makes a
  self-similar population, whose area–perimeter relation P ∝ A^(1/2) has D = 1, where
  clouds show D ≈ 1.35 (Lovejoy 1982, Science 216, 185–187).  Bigger cumulus are clusters of
  turrets and thermals, so a field cumulus is built as one: Poisson(``satellites``) clouds of
  ``satellite_ratio`` × U(0.8, 1.2) the size of their parent on its rim (at 0.85 of its
  measured footprint radius, plus their own radius less the overlap), each with its own rim,
  down to the field's smallest size (the expected count ramps from 0, where a satellite would
  be half the smallest size, to the full count where it reaches it, so a cluster's area grows
  smoothly with its size);
* :func:`measured_cluster` — the cluster as one description (every part's elements with the
  main cloud's noise, medium and profile), measured (:mod:`.columns` at 1/24–1/72 of its
  extent, noise band-limited to those voxels) and scaled so that its projected area is
  exactly size²; optically thin types (τ ≲ 1), whose cloudy area grows faster than the
  square of their scale, take a few fixed-point steps.
"""
from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np

from .. import limits
from . import cloud_types, columns, noise
from .description import CloudDescription, description_from_dict
from .presets import load_cloud_preset as _load_cloud_preset

CALIBRATION_VOXELS_ACROSS = 48
CALIBRATION_SEEDS = (11, 12, 13)
CLUSTER_MAIN_SHARE = 0.7
"""First guess of the main cloud's share of a cluster's size (the cluster is then scaled
to its measured area)."""
CLUSTER_VOXELS_ACROSS = 24
CLUSTER_VOXELS_PER_PART = 8
"""The measurement's voxels: 1/24 of the cluster's extent, finer (down to 1/72) until its
smallest part is 8 voxels wide (noise band-limited to them)."""
ANGLE_JITTER = 0.35
"""Satellites sit at evenly spaced angles about their parent, each moved by up to this share
of the spacing."""
CLUSTER_RIM = 0.85
"""A satellite's centre sits at this share of its parent's measured footprint radius, plus
its own radius less the overlap."""
THIN_OPTICAL_DEPTH = 5.0
"""Types whose optical depth range ends below this are measured with fixed-point steps."""
THIN_SCALE_STEPS = 4
MAX_REGION_M = 50000.0
"""Largest region edge (m)."""


def _number(value, field, low=None, high=None, *, low_open=False, integer=False):
    """A validated number (:mod:`kernels.common`); errors read ``<field>: <reason>``."""
    from .. import common
    if integer:
        return common.integer(value, field, low, high)
    return common.number(value, field, low, high, low_open=low_open)


@dataclass(frozen=True)
class FieldCloud:
    """One cloud of a field: ``name`` (unique in the field), its ``type``, the placed
    ``description`` (world metres), noise ``seed``, the nominal size ``size_m`` (l, m) and
    preset width ``width_m``, ``base_center_m`` (centre of its base before shear),
    ``rotation_z_rad`` and ``layer``."""

    name: str
    type: str
    description: CloudDescription
    seed: int
    size_m: float
    width_m: float
    base_center_m: Tuple[float, float, float]
    rotation_z_rad: float
    layer: str

    def to_dict(self) -> dict:
        return {"name": self.name, "type": self.type, "seed": self.seed, "size_m": self.size_m,
                "width_m": self.width_m, "base_center_m": list(self.base_center_m),
                "rotation_z_rad": self.rotation_z_rad, "layer": self.layer,
                "description": self.description.to_dict()}

    @classmethod
    def from_dict(cls, data, where="cloud") -> "FieldCloud":
        keys = {"name", "type", "seed", "size_m", "width_m", "base_center_m", "rotation_z_rad", "layer",
                "description"}
        if not isinstance(data, dict) or set(data) != keys:
            missing = sorted(keys - set(data)) if isinstance(data, dict) else sorted(keys)
            raise ValueError(f"{where}: expected the keys {', '.join(sorted(keys))}"
                             + (f"; missing {', '.join(missing)}" if missing else ""))
        if data["type"] not in cloud_types.TYPES:
            raise ValueError(f"{where}.type: unknown cloud type {data['type']!r}")
        return cls(name=str(data["name"]), type=data["type"],
                   description=description_from_dict(data["description"], f"{where}.description"),
                   seed=limits.count(data["seed"], f"{where}.seed", "seed"),
                   size_m=_number(data["size_m"], f"{where}.size_m", 0.0, MAX_REGION_M, low_open=True),
                   width_m=_number(data["width_m"], f"{where}.width_m", 0.0, 1e7, low_open=True),
                   base_center_m=tuple(_number(v, f"{where}.base_center_m", -1e9, 1e9)
                                       for v in data["base_center_m"]),
                   rotation_z_rad=_number(data["rotation_z_rad"], f"{where}.rotation_z_rad"),
                   layer=str(data["layer"]))


@functools.lru_cache(maxsize=32)
def load_cloud_preset(name: str) -> CloudDescription:
    """The preset, parsed once per process (descriptions are immutable)."""
    return _load_cloud_preset(name)


@dataclass(frozen=True)
class TypeCalibration:
    """Measured on the type's cloud (adiabatic profile and shear applied), per unit width:
    ``kappa`` = projected area / width², ``radius`` = largest distance of a cloudy column
    from the base centre / width, ``depth`` = (highest voxel − base) / width,
    ``base_offset`` = base altitude − placement origin, / width."""

    kappa: float
    radius: float
    depth: float
    base_offset: float


def sheared(description: CloudDescription, base_z_m: float, shear_xy) -> CloudDescription:
    if shear_xy[0] == 0.0 and shear_xy[1] == 0.0:
        return description
    moved = []
    for e in description.elements:
        x, y, z = e.center_m
        dz = z - base_z_m
        moved.append(e.moved((x + shear_xy[0] * dz, y + shear_xy[1] * dz, z)))
    return dataclasses.replace(description, elements=tuple(moved))


def type_description(type_name: str, center_m, width_m: float, rotation: float, shear_xy,
                      depth_unit: Optional[float]) -> CloudDescription:
    """The preset of ``type_name`` placed (base-centre origin at ``center_m``), with the
    type's adiabatic profile (needs ``depth_unit``, the measured depth / width) and shear."""
    kind = cloud_types.TYPES[type_name]
    placed = load_cloud_preset(kind.preset).placed(center_m=center_m, size_m=width_m, rotation_z_rad=rotation)
    profile = placed.profile
    base_z = profile.base_altitude_m if profile.enabled else center_m[2]
    if kind.adiabatic and depth_unit is not None and profile.enabled:
        depth = max(depth_unit * width_m, 1e-3)
        placed = dataclasses.replace(
            placed, profile=dataclasses.replace(profile, base_ramp_m=depth),
            medium=dataclasses.replace(placed.medium, sigma_t_max_per_m=kind.sigma_t_top_per_km * 1e-3))
    return sheared(placed, base_z, shear_xy)


@functools.lru_cache(maxsize=64)
def calibrate(type_name: str, width_m: float, shear_tilt_deg: float = 0.0) -> TypeCalibration:
    """Measure a type's footprint (:class:`TypeCalibration`) from :mod:`.columns` at
    width/48 voxels over three seeds (mean κ and depth, largest radius).  The depth is
    measured first without the adiabatic ramp (it does not move the top), then κ with it.
    ``width_m`` matters only for thin clouds (the τ ≥ 0.03 mask of a cirrus grows with
    its size); cached per process."""
    kind = cloud_types.TYPES[type_name]
    shear = (math.tan(math.radians(shear_tilt_deg)), 0.0)
    voxel = width_m / CALIBRATION_VOXELS_ACROSS
    preset = load_cloud_preset(kind.preset)
    base_offset = preset.profile.base_altitude_m if preset.profile.enabled else 0.0
    origin = (0.0, 0.0, 0.0)
    depths = []
    for seed in CALIBRATION_SEEDS:
        plain = type_description(type_name, origin, width_m, 0.0, (0.0, 0.0), None)
        measured = columns.from_description(plain, voxel, seed)
        top = np.nanmax(measured.top_m) if measured.tau.size else 0.0
        depths.append((top - base_offset * width_m) / width_m)
    depth = float(np.mean(depths))
    kappas, radii = [], []
    for seed in CALIBRATION_SEEDS:
        described = type_description(type_name, origin, width_m, 0.0, shear, depth)
        measured = columns.from_description(described, voxel, seed)
        kappas.append(measured.projected_area_m2() / width_m ** 2)
        x, y = measured.centres_m()
        mask = measured.mask
        if np.any(mask):
            r = np.hypot(np.broadcast_to(x, mask.shape)[mask], np.broadcast_to(y, mask.shape)[mask])
            radii.append((float(r.max()) + voxel) / width_m)
    if not radii or max(kappas) <= 0.0:
        raise ValueError(f"type: {type_name} at {width_m:g} m is invisible (no column reaches "
                         f"τ ≥ {columns.MASK_OPTICAL_DEPTH})")
    return TypeCalibration(kappa=float(np.mean(kappas)), radius=float(max(radii)), depth=depth,
                           base_offset=base_offset)


def reference_width(name: str, spec) -> float:
    lo, hi = spec.size_range_m(name)
    return round(math.sqrt(lo * hi), 3)


def cloud_seed(field_seed: int, index: int) -> int:
    """A cloud's noise seed: a hash of the field's seed and the cloud's index, within the
    seed range of :data:`kernels.limits.COUNT_LIMITS` (31 bits)."""
    return noise.stream_key(field_seed, 1000 + index) & 0x7FFFFFFF


def shear_vector(spec):
    t = math.tan(math.radians(spec.shear_tilt_deg))
    az = math.radians(spec.shear_azimuth_deg)
    return (t * math.sin(az), t * math.cos(az))


def species_of(name: str, size: float) -> str:
    return cloud_types.cumulus_species(size) if name == cloud_types.CUMULUS_FAMILY else name


def cluster_parts(name: str, main_size: float, cut: float, calibrations, seed: int, wind_azimuth_deg: float = 90.0):
    """Parts (species, l, dx, dy, width, rotation) of a cluster about its centre (module
    docstring, "Clusters"): the main cloud of size ``main_size`` first, then its satellites,
    each ``satellite_ratio`` (× U(0.8, 1.2)) of its parent, down to about the field's smallest
    size.  Wind-aligned types turn to ``wind_azimuth_deg``."""
    kind = cloud_types.TYPES[species_of(name, main_size)]
    rng = np.random.default_rng(seed)
    parts = []

    def add(l, x, y):
        species = species_of(name, l)
        width = l / math.sqrt(calibrations[species].kappa)
        if cloud_types.TYPES[species].wind_aligned:
            rotation = math.radians(90.0 - wind_azimuth_deg) + rng.normal(0.0, math.radians(8.0))
        else:
            rotation = rng.uniform(0.0, 2.0 * math.pi)
        parts.append((species, l, x, y, width, rotation))
        # The expected number of satellites ramps from 0, where they would be half the
        # smallest size, to ``satellites`` where they reach it: a cluster's area then grows
        # smoothly with its size.
        ramp = min(1.0, max(0.0, 2.0 * kind.satellite_ratio * l / cut - 1.0))
        if kind.satellites <= 0.0 or ramp == 0.0:
            return
        count = int(rng.poisson(kind.satellites * ramp))
        if count == 0:
            return
        rim = CLUSTER_RIM * calibrations[species].radius * width
        phase = rng.uniform(0.0, 2.0 * math.pi)
        for k in range(count):
            angle = phase + 2.0 * math.pi * (k + rng.uniform(-ANGLE_JITTER, ANGLE_JITTER)) / count
            l_sat = l * kind.satellite_ratio * rng.uniform(0.8, 1.2)
            sat = species_of(name, l_sat)
            sat_rim = CLUSTER_RIM * calibrations[sat].radius * l_sat / math.sqrt(calibrations[sat].kappa)
            distance = rim + sat_rim * (1.0 - 2.0 * kind.satellite_overlap)
            add(l_sat, x + distance * math.cos(angle), y + distance * math.sin(angle))

    add(main_size, 0.0, 0.0)
    return parts


def cluster_description(name, parts, calibrations, origin_xy, base, shear, rotations, label):
    """One description holding every part's elements, with the main cloud's noise, medium
    and (adiabatic) profile."""
    descriptions = []
    main_depth_m = calibrations[parts[0][0]].depth * parts[0][4]
    for (species, _, dx, dy, width, _), rotation in zip(parts, rotations):
        cal = calibrations[species]
        origin = (origin_xy[0] + dx, origin_xy[1] + dy, base - cal.base_offset * width)
        descriptions.append(type_description(species, origin, width, rotation, shear, main_depth_m / width))
    return dataclasses.replace(descriptions[0], elements=tuple(e for d in descriptions for e in d.elements),
                               name=label)


def measured_cluster(name, size, spec, calibrations, seed, label):
    """(description, scale, footprint radius, parts) of a cluster of total size ``size``:
    the description has its base centre at the origin (base altitude 0) and the field's
    shear; placed at ``scale`` (``description.placed(..., size_m=scale)`` scales every
    length) its measured projected area (:mod:`.columns`, at 1/24–1/72 of its extent) is size²,
    and the footprint radius is the largest distance of a cloudy column from its centre."""
    kind = cloud_types.TYPES[species_of(name, size)]
    main = size * (CLUSTER_MAIN_SHARE if kind.satellites > 0.0 else 1.0)
    parts = cluster_parts(name, main, spec.size_range_m(name)[0], calibrations, seed, spec.shear_azimuth_deg)
    described = cluster_description(name, parts, calibrations, (0.0, 0.0), 0.0, shear_vector(spec),
                                     [p[5] for p in parts], label)
    extent = max(math.hypot(x, y) + calibrations[sp].radius * w for sp, _, x, y, w, _ in parts)
    smallest = min(w for _, _, _, _, w, _ in parts)
    thin = kind.optical_depth_range[1] < THIN_OPTICAL_DEPTH
    if len(parts) == 1 and not thin:
        # A lone cloud of an optically thick type covers κ·width² = size² by its type's
        # calibration, and its footprint radius is the calibrated one: nothing to measure.
        # The part was drawn at the main cloud's share of the size: scale it to the whole.
        species, l_main, _, _, width, _ = parts[0]
        scale = size / l_main
        return described, scale, calibrations[species].radius * width * scale, parts, None
    voxel = max(2.0 * extent / (3 * CLUSTER_VOXELS_ACROSS),
                min(2.0 * extent / CLUSTER_VOXELS_ACROSS, smallest / CLUSTER_VOXELS_PER_PART))
    if thin:   # fine fibres: their own width decides
        voxel = smallest / (2 * CLUSTER_VOXELS_ACROSS)
    scale = 1.0
    # Optically thin types (τ ≲ 1) cover more than scale² when scaled, as their τ grows
    # with their size and more columns pass τ ≥ 0.03: a few fixed-point steps.
    steps = THIN_SCALE_STEPS if thin else 1
    for _ in range(steps):
        probe = described if scale == 1.0 else described.placed(size_m=scale)
        probe = dataclasses.replace(probe, noise=probe.noise.band_limited(voxel * scale))
        measured = columns.from_description(probe, voxel * scale, seed, threads=1)
        area = measured.projected_area_m2()
        if area <= 0.0:
            raise ValueError(f"type: a {size:g} m {kind.name} came out invisible (no column with τ ≥ "
                             f"{columns.MASK_OPTICAL_DEPTH})")
        x, y = measured.centres_m()
        mask = measured.mask
        radius = float(np.hypot(np.broadcast_to(x, mask.shape)[mask],
                                np.broadcast_to(y, mask.shape)[mask]).max()) + voxel * scale
        ratio = size / math.sqrt(area)
        scale *= ratio
        radius *= ratio
        if abs(ratio - 1.0) < 0.01:
            break
    return described, scale, radius, parts, measured
