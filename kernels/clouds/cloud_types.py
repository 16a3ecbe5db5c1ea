"""Cloud types of a field: which preset, at what altitude, how thick, how dense, with sources.

A field (:mod:`.population`) places clouds of these types.  Each type names the cloud
preset that gives its shape (``presets/clouds/<preset>.toml``) and adds what a population
needs and a single hero cloud does not: the layer it lives in, its default base altitude and
sizes, how it is laid out (scattered clouds, or a deck of tiles), and the ranges that
observations give for its geometry and its medium, which ``tests/test_cloud_types.py``
checks on baked clouds.

Sizes are l = √(projected area) of a cloud seen from below (the size variable of Neggers,
Jonker & Siebesma 2003, "Size statistics of cumulus cloud populations in large-eddy
simulations", J. Atmos. Sci. 60, 1060–1074); extinction σt is in km⁻¹ here (the grids store
m⁻¹); optical depth τ is the vertical one, ∫σt dz, over the cloudy columns
(:mod:`.columns`, τ ≥ 0.03).

**Cumulus** (humilis, mediocris, congestus).  Flat bases at the lifting condensation level,
which in a convective boundary layer over land lies at about 0.5–2.5 km in the afternoon
(e.g. Stull 1988, *An Introduction to Boundary Layer Meteorology*, §1.6, §11.3; cumulus top
the mixed layer).  The species differ by vertical extent (WMO *International Cloud Atlas*,
2017 edition, species definitions): humilis of slight vertical extent, flattened (depth
< width); mediocris of moderate extent, about as deep as wide; congestus markedly sprouting,
deeper than wide.  In a field the liquid water grows adiabatically with height above the base,
LWC = C_w·(z − z_b) (Brenguier et al. 2000, J. Atmos. Sci. 57, §2), so with a constant droplet
number σt = 3·LWC/(2ρ_w·r_eff) ∝ (z − z_b)^(2/3) (Stephens 1978, J. Atmos. Sci. 35,
2123–2132): ``adiabatic`` types ramp σt as that power over their whole depth, up to
``sigma_t_top_per_km`` near the top.  (The hero presets keep their short ramp, tuned by
render for close-ups.)  LWC 0.1–1 g·m⁻³ and r_eff 5–15 µm give σt = 20–150 km⁻¹
(3·LWC/(2ρ_w r_eff): 0.1 g·m⁻³ at 7.5 µm → 20 km⁻¹, 1 g·m⁻³ at 10 µm → 150 km⁻¹); tops of
shallow cumulus are sub-adiabatic, so the top values used are 80–110 km⁻¹, rising with the
species' depth.  The optical depth
ranges (the mean τ over a cloud's cloudy columns, what a satellite pixel holding the cloud
retrieves) are the ones these extinctions imply over each species' depth (the adiabatic
column mean is 3/5 of the top value) with the thin edges of the footprint counted.

**Stratocumulus** decks: a layer 200–600 m thick under the boundary-layer inversion at
about 0.5–2 km, base flat, liquid water growing close to adiabatically from base to top,
organised in cells (Wood 2012, "Stratocumulus clouds", Mon. Wea. Rev. 140, 2373–2423).  The
ISCCP classification puts low clouds of optical depth 3.6–23 in the stratocumulus class
(Rossow & Schiffer 1999, "Advances in understanding clouds from ISCCP", Bull. Amer.
Meteor. Soc. 80, 2261–2287, Fig. 1).  LWC 0.05–0.6 g·m⁻³ with r_eff 8–15 µm gives
σt ≈ 5–110 km⁻¹.

**Altocumulus**: the middle étage, bases 2–7 km at mid-latitudes (WMO Cloud Atlas), thin
sheets or patches of small rounded cells of supercooled droplets; ISCCP's middle-level
class of optical depth below 3.6 (Rossow & Schiffer 1999).  Thickness 100–1000 m is used
as the range (most such layers are a few hundred metres).  σt 1–40 km⁻¹ follows from the
optical depth bound over that thickness.

**Cirrus**: ice, bases 6–13 km (lidar climatologies, e.g. Voudouri et al. 2020, ACP 20,
4427–4444: layers observed between 6.5 and 13 km), fibrous and sheared by the wind (fall
streaks); visible optical depth from the subvisual limit 0.03 (Sassen & Cho 1992) to ISCCP's
3.6 for the cirrus class, mean values 0.12–0.17 at mid-latitude lidar stations
(Kienast-Sjögren et al. 2016, ACP 16, 7605–7621); extinction ≈ 0.1–3 km⁻¹; layers 0.5–3 km
thick.  Phase: ice crystals are not Mie spheres; the preset's medium is a Henyey–Greenstein
lobe with g = 0.75, the asymmetry of distorted, complex-shaped crystals whose phase function
has no halo peaks (Macke, Mueller & Raschke 1996, "Single scattering properties of
atmospheric ice crystals", J. Atmos. Sci. 53, 2813–2825; roughened crystals of Yang et al.
2013, J. Atmos. Sci. 70, 330–347, are at 0.75–0.8 in the visible).  The 22° halo of pristine
hexagonal crystals is not modelled.

**Clusters.**  A single preset scaled to every size would make a self-similar population, whose
area–perimeter relation P ∝ A^(1/2) has D = 1, where clouds show D ≈ 1.35 (Lovejoy 1982,
Science 216, 185–187).  Bigger cumulus are clusters of turrets and thermals, so a field
cumulus is built as one: about six clouds of 0.45 its size on its rim, each with its own
rim, down to the field's smallest size.  The count and the ratio give the outline its
lobes; how deeply the satellites overlap their parent sets how sharply the lobes stand out,
and so how fast the perimeter grows with the area.  No observation fixes that overlap, so
it is the one number set to Lovejoy's D: measured on the 20 km benchmark field baked at
40 m (``bench/cloud_field.py``, seeds 1–2), footprints overlapping by 0.2 of a satellite's
radius give D = 1.306, 0.15 gives 1.352 and 0.1 gives 1.369 (0.1 also breaks more
satellites off as separate small clouds, 23 of at least 10 cells against 7); more or
smaller satellites (8 of 0.45, 8 of 0.4) or bigger ones (0.5) leave D at 1.29–1.31
(docs/NUMERICS.md, "Cloud fields").

``cumulus`` (no species) is the family: a field of it picks the species from each cloud's
size, humilis below 700 m, mediocris to 1600 m and congestus above (bigger cumulus are
deeper: the species' depth-to-width order), so one size distribution gives a natural mix.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Tuple

LAYERS = ("low", "middle", "high")
LAYOUTS = ("scattered", "deck")


@dataclass(frozen=True)
class CloudType:
    """One cloud type (module docstring for the sources of every range).

    ``preset``: the cloud preset giving the shape; ``layer``: low, middle or high (types of
    one layer share the non-overlapping placement, layers are independent);
    ``layout``: "scattered" (sizes from the power law, spaced without overlaps) or "deck"
    (tiles of the preset on a lattice, cells dropped or widened for the coverage);
    ``base_altitude_m`` (default) and ``base_altitude_range_m`` (allowed) of the cloud base;
    ``size_range_m``: default (min, max) of l = √(projected area) (deck: the tile size is
    the max); ``depth_to_width``: allowed range of depth / l of a whole cloud (a cluster's
    satellites widen it: the species' own shapes are the presets'); ``thickness_range_m``: allowed
    geometric thickness (None: given by depth_to_width); ``extinction_range_per_km`` and
    ``optical_depth_range``: observed ranges of σt in the cloud body and of vertical τ;
    ``adiabatic``: σt ∝ (z − z_b)^(2/3) over the cloud's depth, up to
    ``sigma_t_top_per_km`` (else the preset's medium); ``wind_aligned``: elongated along the
    wind (cirrus fibres) instead of a random rotation; ``satellites``, ``satellite_ratio``,
    ``satellite_overlap``: a cloud is a cluster: about ``satellites`` smaller clouds of
    ``satellite_ratio`` its size sit on its rim, their footprints overlapping it by
    ``satellite_overlap`` of their radius, and so on down to the field's smallest size
    (:mod:`.population`, "Clusters"); ``may_overlap``: placed independently of each other
    (thin ice layers overlap freely; :mod:`.population`, "Spacing")."""

    name: str
    title: str
    preset: str
    layer: str
    layout: str
    base_altitude_m: float
    base_altitude_range_m: Tuple[float, float]
    size_range_m: Tuple[float, float]
    depth_to_width: Tuple[float, float]
    thickness_range_m: Optional[Tuple[float, float]]
    extinction_range_per_km: Tuple[float, float]
    optical_depth_range: Tuple[float, float]
    adiabatic: bool = False
    sigma_t_top_per_km: Optional[float] = None
    wind_aligned: bool = False
    satellites: float = 0.0
    satellite_ratio: float = 0.45
    satellite_overlap: float = 0.15
    may_overlap: bool = False


TYPES = {t.name: t for t in (
    CloudType("cumulus-humilis", "Cumulus humilis", "cumulus-humilis", "low", "scattered",
              1500.0, (400.0, 3000.0), (150.0, 1000.0), (0.1, 1.0), None, (20.0, 150.0), (1.0, 60.0),
              adiabatic=True, sigma_t_top_per_km=80.0, satellites=6.0),
    CloudType("cumulus-mediocris", "Cumulus mediocris", "cumulus-mediocris", "low", "scattered",
              1500.0, (400.0, 3000.0), (500.0, 2000.0), (0.4, 1.3), None, (20.0, 150.0), (3.0, 150.0),
              adiabatic=True, sigma_t_top_per_km=95.0, satellites=6.0),
    CloudType("cumulus-congestus", "Cumulus congestus", "cumulus-congestus", "low", "scattered",
              1500.0, (400.0, 3000.0), (1200.0, 4000.0), (1.0, 3.0), None, (20.0, 150.0), (10.0, 400.0),
              adiabatic=True, sigma_t_top_per_km=110.0, satellites=6.0),
    CloudType("stratocumulus", "Stratocumulus deck", "stratocumulus", "low", "deck",
              800.0, (300.0, 2500.0), (3000.0, 3000.0), (0.0, 1.0), (200.0, 600.0), (5.0, 110.0),
              (3.6, 23.0), adiabatic=True, sigma_t_top_per_km=70.0),
    CloudType("altocumulus", "Altocumulus", "altocumulus", "middle", "deck",
              4000.0, (2000.0, 7000.0), (3000.0, 3000.0), (0.0, 1.0), (100.0, 1000.0), (1.0, 40.0),
              (0.03, 3.6)),
    CloudType("cirrus", "Cirrus", "cirrus", "high", "scattered",
              9000.0, (6000.0, 13000.0), (2000.0, 5000.0), (0.0, 1.0), (500.0, 3000.0), (0.1, 3.0),
              (0.03, 3.6), wind_aligned=True, may_overlap=True),
)}
"""The types by name (module docstring)."""

CUMULUS_FAMILY = "cumulus"
CUMULUS_SPECIES = (("cumulus-humilis", 700.0), ("cumulus-mediocris", 1600.0), ("cumulus-congestus", None))
"""(species, upper size limit in m of l) in order; the last has no upper limit."""
CUMULUS_FAMILY_SIZE_RANGE_M = (200.0, 2000.0)


def type_names() -> list:
    """Every name a field accepts: the types and the ``cumulus`` family."""
    return sorted(TYPES) + [CUMULUS_FAMILY]


def get_type(name: str) -> CloudType:
    if name not in TYPES:
        raise ValueError(f"type: unknown cloud type {name!r}; known: {', '.join(type_names())}")
    return TYPES[name]


def cumulus_species(size_m: float) -> str:
    """The cumulus species of a cloud of size l (m) in a ``cumulus`` field."""
    for name, upper in CUMULUS_SPECIES:
        if upper is None or size_m < upper:
            return name
    raise AssertionError("unreachable")


def members(name: str) -> tuple:
    """The types a field name stands for (the family's species, or the type itself)."""
    if name == CUMULUS_FAMILY:
        return tuple(species for species, _ in CUMULUS_SPECIES)
    return (get_type(name).name,)


def default_size_range_m(name: str) -> tuple:
    if name == CUMULUS_FAMILY:
        return CUMULUS_FAMILY_SIZE_RANGE_M
    return get_type(name).size_range_m


def layer_of(name: str) -> str:
    return TYPES[members(name)[0]].layer


def layout_of(name: str) -> str:
    return TYPES[members(name)[0]].layout


def base_altitude_m(name: str) -> float:
    return TYPES[members(name)[0]].base_altitude_m


def base_altitude_range_m(name: str) -> tuple:
    return TYPES[members(name)[0]].base_altitude_range_m
