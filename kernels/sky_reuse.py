"""Time-lapse skies: bake only when the Sun has moved enough to change the sky beyond the tolerance.

A horizontally homogeneous atmosphere makes the sky a function of the Sun's *elevation*
and of the view direction relative to the Sun's azimuth (kernels/sky/table.py).  So:

* **azimuth** costs nothing: a bake for azimuth φ₀ serves azimuth φ rotated by φ − φ₀
  about +Z (:func:`rotation_z_rad`; in Blender a Mapping node before the Environment
  Texture).  Cycles then samples the same smooth function on a grid shifted in phase,
  which is no larger an error than the texture's own interpolation;
* **elevation** is what a bake buys.  Between two baked elevations e_a < e_b a frame at e
  gets the per-pixel *geometric* interpolation L = L_a^(1−t) · L_b^t, t = (e − e_a)/(e_b − e_a)
  (:func:`interpolate_images`): the sky's radiance falls roughly exponentially as the Sun
  sets, so interpolating its logarithm is exact for an exponential and measured 2–7× more
  accurate than linear interpolation at 3°–60° and −4° (docs/NUMERICS.md "Time-lapse").
  Where a pixel is 0 in either bake (the Earth's shadow, a clipped colour channel) it is
  interpolated linearly.

The interpolation error is the second-order term of Lagrange interpolation (e.g.
Abramowitz & Stegun 1964, eq. 25.2.3 with n = 1): max over directions of the relative
luminance error ≈ C(e)·(e − e_a)(e_b − e), with C(e) measured per elevation against fresh
bakes (``bench/sun_motion.py --write-model`` → kernels/data/measured_sun_motion.toml,
:func:`load_curvatures`).  C grows by three orders of magnitude from noon to twilight (0.006
per deg² at 60°, 0.26 at 3°, 1.7 at −4°), so the elevation step a tolerance allows is
measured per situation, not one constant.

The budget for that error (:func:`reuse_budgets`): the sky tolerance T is already shared as
T/2 for the quadrature settings and T/2 for the species left out (skyaddon's sky bake);
the quadrature settings chosen for T/2 have a *measured* error per situation (sunset,
midday, twilight columns of the measured sky error table), usually well under T/2.  What
they leave of T/2 goes to the reuse: b(e) = T/2 − measured error of the chosen settings in
the situation of e.  So the total stays within T (the three relative errors add at most).
T = 0 (the converged defaults) leaves nothing: every distinct elevation is baked.

:func:`plan` chooses the bakes from the model alone: frames in time order, greedily the
farthest next key frame whose interpolation keeps every frame in between within its budget
(with ``CURVATURE_SAFETY`` on C), never interpolating across a frame outside the two keys'
elevations or across the night.  :class:`kernels.sky_sequence.SkySequence` bakes them and
checks the model against the bakes themselves (another atmosphere than the measured one can
have a C several times larger), adding keys where it was too optimistic.  Night (Sun below −18°, :data:`kernels.solar.NIGHT_ELEVATION_DEG`)
bakes nothing: the sky is black and the sun lamp off.

No bpy here; NumPy arrays, degrees, relative errors.
"""
import dataclasses
import math
import os
import tomllib

import numpy as np

from . import common, solar

MEASURED_SUN_MOTION_PATH = os.path.join(common.DATA_DIR, "measured_sun_motion.toml")
CURVATURE_SAFETY = 1.25
"""Factor on the measured curvature C(e): covers the atmospheres and settings the table was
not measured with (the bench reports the measured ratio) and C's interpolation between the
measured elevations."""
TOLERANCE_SHARE = 0.5        # of the sky tolerance, given to the quadrature settings (as sky_world)
SITUATION_LIMITS_DEG = (0.0, 20.0)
"""Elevation limits of the measured situations: twilight below 0°, sunset from 0° to 20°
(measured at 3°), midday above (measured at 60°)."""
ELEVATION_KEY_DECIMALS = 9    # elevations equal to 1e-9° share a bake


def situation(elevation_deg):
    """'twilight', 'sunset' or 'midday': the measured situation whose error stands for ``elevation_deg``."""
    if elevation_deg < SITUATION_LIMITS_DEG[0]:
        return "twilight"
    return "sunset" if elevation_deg < SITUATION_LIMITS_DEG[1] else "midday"


# ----- the measured curvature table -------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Curvatures:
    """C(e), the measured interpolation curvature (relative error per deg²) at elevations e."""

    elevations_deg: np.ndarray
    curvature_per_deg2: np.ndarray
    meta: dict

    def at(self, lo_deg, hi_deg):
        """The largest C over [lo, hi] (and the measured points around it), times the safety."""
        e = self.elevations_deg
        lo, hi = min(lo_deg, hi_deg), max(lo_deg, hi_deg)
        first = max(0, int(np.searchsorted(e, lo, side="right")) - 1)
        last = min(len(e) - 1, int(np.searchsorted(e, hi, side="left")))
        return CURVATURE_SAFETY * float(self.curvature_per_deg2[first:last + 1].max())


def load_curvatures(path=None):
    """The measured C(e) table (written by ``bench/sun_motion.py --write-model``)."""
    path = MEASURED_SUN_MOTION_PATH if path is None else path
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path}: no measured sun-motion table; run "
                                f"`.venv/bin/python bench/sun_motion.py --write-model`")
    with open(path, "rb") as handle:
        data = tomllib.load(handle)
    rows = data.get("elevation")
    if not isinstance(rows, list) or len(rows) < 2:
        raise ValueError(f"{path}: expected [[elevation]] tables")
    elevations, curvatures = [], []
    for index, row in enumerate(rows):
        try:
            e, c = float(row["elevation_deg"]), float(row["curvature_per_deg2"])
        except (KeyError, TypeError, ValueError):
            raise ValueError(f"{path}: elevation[{index}]: needs numbers elevation_deg and "
                             f"curvature_per_deg2") from None
        if not (math.isfinite(e) and math.isfinite(c) and c >= 0):
            raise ValueError(f"{path}: elevation[{index}]: must be finite with curvature >= 0")
        elevations.append(e)
        curvatures.append(c)
    order = np.argsort(elevations)
    e = np.asarray(elevations)[order]
    if np.any(np.diff(e) <= 0):
        raise ValueError(f"{path}: elevations must be distinct")
    return Curvatures(e, np.asarray(curvatures)[order], dict(data.get("meta", {})))


# ----- budgets ----------------------------------------------------------------------------
def situation_errors(choice, measured=None):
    """{situation: measured relative_max} of the sky settings ``choice``
    (a :func:`kernels.scene_needs.choose_sky_quality` result), from the measured sky error table."""
    from . import quality_model

    rows = quality_model.load_measured_sky_errors() if measured is None else measured
    names = ("sunset", "midday", "twilight")
    for row in rows:
        if (int(row["wavelengths"]), int(row["view_steps"]), row["table"]) == \
                (int(choice["wavelengths"]), int(choice["view_steps"]), choice["table"]):
            errors = {name: float(row[f"relative_max_{name}"]) for name in names}
            break
    else:
        raise ValueError(f"sky_settings: {choice!r} is not a row of the measured sky error table")
    if "multiple_scattering" in choice:
        # The multiple-scattering part adds its own measured error (kernels.scene_needs.combined_rows).
        for row in quality_model.load_measured_multiple_scattering_errors():
            if row["multiple_scattering"] == choice["multiple_scattering"] and (
                    choice["multiple_scattering"] != "accurate" or int(row["orders"]) == int(choice["orders"])):
                return {name: errors[name] + float(row[f"relative_max_{name}"]) for name in names}
        raise ValueError(f"sky_settings: {choice!r} has no row in the measured multiple-scattering table")
    return errors


def reuse_budgets(elevations_deg, tolerance, errors_by_situation):
    """Per-frame relative error the reuse may add: T/2 − the settings' measured error in that
    frame's situation, never below 0 (T = 0: all zero)."""
    tol = float(tolerance)
    if not (math.isfinite(tol) and tol >= 0):
        raise ValueError(f"sky_tolerance: must be finite and >= 0, got {tolerance!r}")
    if tol == 0.0:
        return np.zeros(len(elevations_deg))
    return np.array([max(0.0, TOLERANCE_SHARE * tol - errors_by_situation[situation(e)])
                     for e in elevations_deg])


def choose_settings(elevations_deg, tolerance, curvatures=None, measured=None):
    """Sky settings for a time-lapse: of the measured settings within T/2 (and CIEDE2000 ≤ 1,
    :func:`kernels.scene_needs.choose_sky_quality`), the one whose plan costs least, i.e. the
    model's bakes (:func:`initial_keys` with that row's per-situation errors) × its measured
    bake time.  A more accurate row leaves a larger reuse budget and so may need fewer bakes.
    Returns the choice dict plus ``"situation_errors"`` and ``"predicted_bakes"``; None for
    T = 0 (the converged defaults, every distinct elevation baked)."""
    from . import scene_needs

    tol = common.number(tolerance, "sky_tolerance", 0.0, 1.0)
    if tol == 0.0:
        return None
    e = np.asarray(elevations_deg, dtype=np.float64)
    curv = load_curvatures() if curvatures is None else curvatures
    counts = {}

    def bakes(row):
        key = (int(row["wavelengths"]), int(row["view_steps"]), row["table"], row.get("multiple_scattering"),
               int(row.get("orders", 0)))
        if key not in counts:
            errors = {name: float(row[f"relative_max_{name}"]) for name in ("sunset", "midday", "twilight")}
            keys = initial_keys(e, reuse_budgets(e, tol, errors), curv)
            counts[key] = len({elevation_key(e[k]) for k in keys})
        return counts[key]

    choice = scene_needs.choose_sky_quality(TOLERANCE_SHARE * tol, measured=measured,
                                            cost=lambda row: bakes(row) * float(row["seconds_c"]))
    choice["situation_errors"] = situation_errors(choice, measured)
    choice["predicted_bakes"] = counts[(choice["wavelengths"], choice["view_steps"], choice["table"],
                                        choice["multiple_scattering"], int(choice["orders"]))]
    return choice


# ----- the plan ---------------------------------------------------------------------------
@dataclasses.dataclass
class FramePlan:
    """How one frame gets its sky: ``kind`` 'bake' (its own elevation is baked), 'reuse'
    (a bake of the same elevation, rotated), 'interpolate' (between two baked elevations with
    weight ``t`` toward the second), or 'night' (black sky, sun lamp off, nothing baked).
    ``predicted_error`` is the curvature model's bound times ``verified_ratio`` (≥ 1 where the
    bakes themselves showed the model too optimistic, see :class:`SkySequence`)."""

    index: int
    elevation_deg: float
    azimuth_deg: float
    kind: str
    bakes: tuple = ()            # baked elevations used (one or two)
    t: float = 0.0
    predicted_error: float = 0.0
    budget: float = 0.0
    verified_ratio: float = 1.0

    def as_dict(self):
        return {"index": self.index, "sun_elevation_deg": self.elevation_deg, "sun_azimuth_deg": self.azimuth_deg,
                "sky": self.kind, "sky_bakes_deg": list(self.bakes), "interpolation_t": self.t,
                "predicted_reuse_error": self.predicted_error, "reuse_budget": self.budget,
                "verified_ratio": self.verified_ratio}


def elevation_key(elevation_deg):
    return round(float(elevation_deg), ELEVATION_KEY_DECIMALS)


def check_inputs(elevations_deg, azimuths_deg, budgets):
    # Elevations equal to ELEVATION_KEY_DECIMALS share a bake, so they are compared rounded.
    e = np.round(np.asarray(elevations_deg, dtype=np.float64), ELEVATION_KEY_DECIMALS)
    a = np.asarray(azimuths_deg, dtype=np.float64)
    b = np.asarray(budgets, dtype=np.float64)
    if not (e.shape == a.shape == b.shape and e.ndim == 1 and e.size > 0):
        raise ValueError("elevations_deg, azimuths_deg, budgets: expected 1-D arrays of one length > 0")
    if not (np.all(np.isfinite(e)) and np.all(np.abs(e) <= 90.0) and np.all(np.isfinite(a))
            and np.all(np.isfinite(b)) and np.all(b >= 0)):
        raise ValueError("elevations_deg, azimuths_deg, budgets: must be finite, |elevation| <= 90, budgets >= 0")
    return e, a, b


def daylight_runs(elevations_deg):
    """(first, last) frame indices of each run of consecutive frames not in the night."""
    runs, start = [], None
    for k, elevation in enumerate(elevations_deg):
        if elevation < solar.NIGHT_ELEVATION_DEG:
            if start is not None:
                runs.append((start, k - 1))
            start = None
        elif start is None:
            start = k
    if start is not None:
        runs.append((start, len(elevations_deg) - 1))
    return runs


class Model:
    """The predicted interpolation error between key frames, with verified ratios."""

    def __init__(self, e, b, curvatures):
        self.e, self.b, self.curv = e, b, curvatures

    def predicted(self, i, j, k):
        e = self.e
        if e[k] == e[i] or e[k] == e[j]:
            return 0.0
        return self.curv.at(e[i], e[j]) * abs(e[k] - e[i]) * abs(e[j] - e[k])

    def fits(self, i, j, ratio=1.0):
        """Frames strictly between keys i and j are all within their budgets (no extrapolation)."""
        e, b = self.e, self.b
        lo, hi = min(e[i], e[j]), max(e[i], e[j])
        for k in range(i + 1, j):
            if not lo <= e[k] <= hi:
                return False
            if e[k] != e[i] and e[k] != e[j] and (b[k] <= 0 or ratio * self.predicted(i, j, k) > b[k]):
                return False
        return True


def initial_keys(elevations_deg, budgets, curvatures=None):
    """Key frame indices: per daylight run, greedily the farthest next key the model allows."""
    e = np.round(np.asarray(elevations_deg, dtype=np.float64), ELEVATION_KEY_DECIMALS)
    b = np.asarray(budgets, dtype=np.float64)
    curv = load_curvatures() if curvatures is None and np.any(b > 0) else curvatures
    model = Model(e, b, curv)
    keys = []
    for first, last in daylight_runs(e):
        i = first
        keys.append(i)
        while i < last:
            j = i + 1
            while j + 1 <= last and model.fits(i, j + 1):
                j += 1
            keys.append(j)
            i = j
    return keys


def frame_plans(elevations_deg, azimuths_deg, budgets, keys, curvatures=None, ratios=None):
    """The :class:`FramePlan` of every frame for the key frames ``keys`` (sorted indices)."""
    e, a, b = check_inputs(elevations_deg, azimuths_deg, budgets)
    curv = load_curvatures() if curvatures is None and np.any(b > 0) else curvatures
    model = Model(e, b, curv)
    ratios = ratios or {}
    keys = sorted(set(int(k) for k in keys))
    frames = [None] * e.size
    baked = set()
    for k in keys:
        key = elevation_key(e[k])
        frames[k] = FramePlan(k, float(e[k]), float(a[k]), "reuse" if key in baked else "bake", (key,),
                              budget=float(b[k]))
        baked.add(key)
    for i, j in zip(keys, keys[1:]):
        ratio = max(1.0, ratios.get((i, j), 1.0))
        for m in range(i + 1, j):
            if e[m] < solar.NIGHT_ELEVATION_DEG:
                continue
            if e[m] == e[i] or e[m] == e[j]:
                frames[m] = FramePlan(m, float(e[m]), float(a[m]), "reuse", (elevation_key(e[m]),),
                                      budget=float(b[m]))
            else:
                t = float((e[m] - e[i]) / (e[j] - e[i]))
                frames[m] = FramePlan(m, float(e[m]), float(a[m]), "interpolate",
                                      (elevation_key(e[i]), elevation_key(e[j])), t,
                                      ratio * model.predicted(i, j, m), float(b[m]), ratio)
    for k in range(e.size):
        if frames[k] is None:
            if e[k] >= solar.NIGHT_ELEVATION_DEG:
                raise ValueError(f"keys: frame {k} (sun {e[k]:.3f}°) is neither a key nor between two keys")
            frames[k] = FramePlan(k, float(e[k]), float(a[k]), "night")
    return frames


def plan(elevations_deg, azimuths_deg, budgets, curvatures=None):
    """The model's plan (no bake made): :func:`initial_keys` → :func:`frame_plans`."""
    e, a, b = check_inputs(elevations_deg, azimuths_deg, budgets)
    return frame_plans(e, a, b, initial_keys(e, b, curvatures), curvatures)


def bake_elevations(frames):
    """The distinct elevations the plan bakes, in the order first needed."""
    return [f.bakes[0] for f in frames if f.kind == "bake"]


# ----- images ------------------------------------------------------------------------------
def interpolate_images(first, second, t):
    """Per-pixel geometric interpolation first^(1−t)·second^t (linear where either is ≤ 0)."""
    a = np.asarray(first, dtype=np.float32)
    b = np.asarray(second, dtype=np.float32)
    if a.shape != b.shape:
        raise ValueError(f"images: shapes differ, {a.shape} and {b.shape}")
    t = float(t)
    if not 0.0 <= t <= 1.0:
        raise ValueError(f"t: must lie in [0, 1], got {t!r}")
    if t == 0.0:
        return a.copy()
    if t == 1.0:
        return b.copy()
    positive = (a > 0) & (b > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        geometric = np.exp((1.0 - t) * np.log(np.where(positive, a, 1.0)) + t * np.log(np.where(positive, b, 1.0)))
    return np.where(positive, geometric, (1.0 - t) * a + t * b).astype(np.float32)


def rotation_z_rad(azimuth_deg, baked_azimuth_deg=0.0):
    """Rotation about +Z (radians, counter-clockwise seen from above, Blender's sense) that turns
    a sky baked for ``baked_azimuth_deg`` into the sky for ``azimuth_deg`` (azimuths clockwise
    from north): a clockwise turn by the azimuth difference."""
    return -math.radians(float(azimuth_deg) - float(baked_azimuth_deg))


def rotate_directions(directions, rotation_rad):
    """Directions (N, 3) rotated by ``rotation_rad`` about +Z (counter-clockwise from above)."""
    c, s = math.cos(rotation_rad), math.sin(rotation_rad)
    d = np.asarray(directions, dtype=np.float64)
    return np.stack([c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1], d[:, 2]], axis=-1)
