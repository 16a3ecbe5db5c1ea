"""Meta elements: the implicit primitives a cloud is built from, mirroring Blender's.

A :class:`MetaElement` carries exactly what Blender's ``bpy.types.MetaElement`` carries
(``type``, ``co``, ``rotation``, ``radius``, ``size_x/y/z``, ``stiffness``,
``use_negative``), but in world space and in metres, so the add-on can hand over the
elements of a metaball object after applying the object's matrix.

Field of one element (Blender ``source/blender/blenkernel/intern/mball_tessellate.cc``,
``densfunc``; the Wyvill "soft object" kernel, Wyvill, McPheeters & Wyvill 1986, as
used in Ebert et al., *Texturing & Modeling*, 3rd ed., ch. 8)::

    f_i(p) = ± s_i · max(0, 1 − |D_i(p)|² / R_i²)³

with ``s_i`` the stiffness (Blender clamps it to 10), ``R_i`` the radius in metres and
``D_i`` the element-local offset vector, shape dependent (Blender's ``densfunc``):

* BALL:      D = q
* ELLIPSOID: D = q / size            (component-wise; influence semi-axes R·size)
* CAPSULE:   D = q − clamp(q, box(size_x, 0, 0))       ("TUBE": a segment along local x)
* PLANE:     D = q − clamp(q, box(size_x, size_y, 0))
* CUBE:      D = q − clamp(q, box(size_x, size_y, size_z))

where ``q = Rᵀ(p − centre)`` is the point in the element's frame (rotation from the
unit quaternion ``rotation_wxyz``).  Negative elements subtract their field.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Tuple

import numpy as np

from .. import common

KINDS = ("BALL", "ELLIPSOID", "CAPSULE", "PLANE", "CUBE")
KIND_CODES = {name: code for code, name in enumerate(KINDS)}
"""Integer codes shared with the C kernel (``clouds.c``); keep the order."""

MAX_STIFFNESS = 10.0
"""Blender clamps stiffness to 10 when it builds the field (mball_tessellate.cc)."""

MAX_ABS_COORDINATE_M = 1.0e9
"""Positions and sizes beyond a million kilometres are refused as nonsense input."""


def quaternion_to_matrix(wxyz) -> np.ndarray:
    """Rotation matrix (3×3, columns = the element's local axes in world space) of a unit
    quaternion (w, x, y, z), the convention of Blender's ``mathutils.Quaternion``."""
    w, x, y, z = wxyz
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ],
        dtype=np.float64,
    )


def quaternion_multiply(a, b):
    """Hamilton product a·b of (w, x, y, z) quaternions (rotation b, then a)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


@dataclass(frozen=True)
class MetaElement:
    """One implicit primitive, world space, metres (see the module docstring for its field).

    ``kind``: "BALL", "ELLIPSOID", "CAPSULE", "PLANE" or "CUBE" (Blender's names).
    ``center_m``: position (Blender ``co`` after the object matrix).
    ``radius_m``: influence radius R (> 0): the field is exactly zero beyond it.
    ``rotation_wxyz``: unit quaternion (normalised here; must not be zero).
    ``size_m``: Blender's size_x/y/z: half-lengths of the segment/rectangle/box the ball
    is swept along (CAPSULE/PLANE/CUBE, ≥ 0), or the stretch factors of an ELLIPSOID
    (dimensionless despite the name, > 0; Blender stores both in the same fields).
    ``stiffness``: s in (0, 10]; the field's peak value (Blender default 2).
    ``negative``: subtract this element's field (carves density away).
    """

    kind: str
    center_m: Tuple[float, float, float]
    radius_m: float
    rotation_wxyz: Tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    size_m: Tuple[float, float, float] = (0.0, 0.0, 0.0)
    stiffness: float = 2.0
    negative: bool = False
    _matrix: np.ndarray = field(init=False, repr=False, compare=False)

    def __init__(self, kind, center_m, radius_m, *, rotation_wxyz=(1.0, 0.0, 0.0, 0.0),
                 size_m=(0.0, 0.0, 0.0), stiffness=2.0, negative=False):
        if not isinstance(kind, str) or kind.upper() not in KINDS:
            raise ValueError(f"kind: must be one of {', '.join(KINDS)}, got {kind!r}")
        kind = kind.upper()
        center = common.vector(center_m, "center_m", 3, bound=MAX_ABS_COORDINATE_M)
        radius = common.number(radius_m, "radius_m", 0.0, MAX_ABS_COORDINATE_M, low_open=True)
        quat = np.asarray(common.vector(rotation_wxyz, "rotation_wxyz", 4, bound=MAX_ABS_COORDINATE_M))
        norm = float(np.linalg.norm(quat))
        if norm < 1e-12:
            raise ValueError(f"rotation_wxyz must be a non-zero quaternion, got {rotation_wxyz!r}")
        quat = quat / norm
        size = common.vector(size_m, "size_m", 3, bound=MAX_ABS_COORDINATE_M)
        if kind == "ELLIPSOID":
            if min(size) <= 0.0:
                raise ValueError(f"size_m must be > 0 on every axis for an ELLIPSOID, got {size_m!r}")
        elif min(size) < 0.0:
            raise ValueError(f"size_m must be ≥ 0, got {size_m!r}")
        stiff = common.number(stiffness, "stiffness", 0.0, low_open=True)
        object.__setattr__(self, "kind", kind)
        object.__setattr__(self, "center_m", center)
        object.__setattr__(self, "radius_m", radius)
        object.__setattr__(self, "rotation_wxyz", tuple(float(x) for x in quat))
        object.__setattr__(self, "size_m", size)
        # Blender clamps stiffness to 10 when it builds the field; do it here so the
        # content hash of two descriptions that render identically is identical.
        object.__setattr__(self, "stiffness", min(stiff, MAX_STIFFNESS))
        object.__setattr__(self, "negative", common.boolean(negative, "negative"))
        object.__setattr__(self, "_matrix", quaternion_to_matrix(self.rotation_wxyz))

    @property
    def rotation_matrix(self) -> np.ndarray:
        """3×3 rotation, local → world."""
        return self._matrix.copy()

    @property
    def local_half_extent_m(self) -> np.ndarray:
        """Half extents of the influence region in the element's own frame (metres);
        the same numbers Blender's ``init_meta`` uses for the element's bounding box."""
        r = self.radius_m
        sx, sy, sz = self.size_m
        if self.kind == "BALL":
            return np.array([r, r, r])
        if self.kind == "ELLIPSOID":
            return np.array([r * sx, r * sy, r * sz])
        if self.kind == "CAPSULE":
            return np.array([r + sx, r, r])
        if self.kind == "PLANE":
            return np.array([r + sx, r + sy, r])
        return np.array([r + sx, r + sy, r + sz])

    def world_bounds_m(self, margin_m: float = 0.0):
        """World AABB (min, max) of the influence region, grown by ``margin_m`` per axis."""
        half = np.abs(self._matrix) @ self.local_half_extent_m + margin_m
        center = np.asarray(self.center_m)
        return center - half, center + half

    def to_local(self, points_m: np.ndarray) -> np.ndarray:
        """Points (..., 3) in world metres → the element's frame, q = Rᵀ(p − centre)."""
        return (np.asarray(points_m, dtype=np.float64) - np.asarray(self.center_m)) @ self._matrix

    def offset_vector(self, local: np.ndarray) -> np.ndarray:
        """Blender's shape-dependent offset D (module docstring) of local points (..., 3)."""
        sx, sy, sz = self.size_m
        if self.kind == "BALL":
            return local
        if self.kind == "ELLIPSOID":
            return local / np.array([sx, sy, sz])
        box = {"CAPSULE": (sx, 0.0, 0.0), "PLANE": (sx, sy, 0.0), "CUBE": (sx, sy, sz)}[self.kind]
        box = np.array(box)
        return local - np.clip(local, -box, box)

    def field(self, points_m: np.ndarray) -> np.ndarray:
        """Signed field f_i at world points (..., 3): ± s·max(0, 1 − |D|²/R²)³ (Blender
        ``densfunc``).  |D|/R is formed before squaring so that a tiny radius gives a huge
        ratio (field 0) instead of 0·∞ = NaN."""
        ratio = np.linalg.norm(self.offset_vector(self.to_local(points_m)), axis=-1) / self.radius_m
        base = np.maximum(0.0, 1.0 - ratio * ratio)
        value = self.stiffness * base * base * base
        return -value if self.negative else value

    def field_gradient(self, points_m: np.ndarray) -> np.ndarray:
        """∇f_i (m⁻¹, world frame) at world points (..., 3), the derivative of the module
        docstring's field: f = s·u³ with u = 1 − |D|²/R², so ∇_q f = −3·s·u²·∇_q|D|²/R²
        with ∇_q|D|² = 2q (BALL), 2·D/size (ELLIPSOID, D = q/size) and 2·D for
        CAPSULE/PLANE/CUBE (the clamped part of q has zero derivative where it moves);
        ∇_p = Rot·∇_q since q = Rotᵀ(p − centre).  0 outside the influence."""
        local = self.to_local(points_m)
        offset = self.offset_vector(local)
        ratio = np.linalg.norm(offset, axis=-1) / self.radius_m
        base = np.maximum(0.0, 1.0 - ratio * ratio)
        if self.kind == "ELLIPSOID":
            offset = offset / np.array(self.size_m)
        # 2·D·(−3·s·u²/R²), in the element's frame, then rotated to the world.
        factor = -6.0 * self.stiffness * base * base / (self.radius_m * self.radius_m)
        local_gradient = offset * factor[..., None]
        gradient = local_gradient @ self._matrix.T
        return -gradient if self.negative else gradient

    def reaches(self, points_m: np.ndarray, slack_m) -> np.ndarray:
        """Conservative test: True where the influence region, grown by ``slack_m`` (metres),
        contains the point.  Used to cull 8³ bricks (slack = brick half diagonal + warp)."""
        local = self.to_local(points_m)
        slack = np.asarray(slack_m, dtype=np.float64)
        if self.kind == "ELLIPSOID":
            # Scaling by 1/size shrinks distances by at most 1/min(size), so a point within
            # slack of the ellipsoid satisfies |q/size| ≤ R + slack/min(size).
            size = np.array(self.size_m)
            return np.linalg.norm(local / size, axis=-1) <= self.radius_m + slack / size.min()
        return np.linalg.norm(self.offset_vector(local), axis=-1) <= self.radius_m + slack

    def field_upper_bound(self, points_m: np.ndarray, slack_m) -> np.ndarray:
        """Upper bound of |f_i| over the ball of radius ``slack_m`` around each point.

        |D| is 1-Lipschitz in p for BALL/CAPSULE/PLANE/CUBE (it is the distance to a point,
        segment, rectangle or box in the element's frame) and (1/min size)-Lipschitz for an
        ELLIPSOID, so |D| ≥ |D(p)| − L·slack inside the ball, and the kernel, decreasing in
        |D|, is at most s·max(0, 1 − lb²/R²)³ there."""
        local = self.to_local(points_m)
        slack = np.asarray(slack_m, dtype=np.float64)
        if self.kind == "ELLIPSOID":
            size = np.array(self.size_m)
            lower = np.linalg.norm(local / size, axis=-1) - slack / size.min()
        else:
            lower = np.linalg.norm(self.offset_vector(local), axis=-1) - slack
        ratio = np.maximum(lower, 0.0) / self.radius_m
        base = np.maximum(0.0, 1.0 - ratio * ratio)
        return self.stiffness * base * base * base

    def surface_radius_m(self, threshold: float) -> float:
        """Radius where an isolated element's field equals ``threshold`` (its visible
        metaball surface): R·sqrt(1 − (T/s)^(1/3)); 0 when s ≤ T (Blender draws nothing)."""
        if self.stiffness <= threshold:
            return 0.0
        return self.radius_m * math.sqrt(1.0 - (threshold / self.stiffness) ** (1.0 / 3.0))

    @classmethod
    def _derived(cls, kind, center, radius, quat, size, stiffness, negative) -> "MetaElement":
        """An element computed from a validated one by finite arithmetic (a placement or a
        shear): only what arithmetic can break is checked (finiteness and the coordinate
        bound), which makes placing the tens of thousands of elements of a field cheap."""
        values = (*center, radius, *size)
        if not all(math.isfinite(v) and abs(v) <= MAX_ABS_COORDINATE_M for v in values) or radius <= 0.0:
            return cls(kind, center, radius, rotation_wxyz=quat, size_m=size, stiffness=stiffness,
                       negative=negative)   # the full validation, with its error message
        # Normalised exactly as __init__ does, so a file written and read back is identical.
        array = np.asarray(quat, dtype=np.float64)
        quat = tuple(float(x) for x in array / float(np.linalg.norm(array)))
        element = object.__new__(cls)
        for name, value in (("kind", kind), ("center_m", tuple(center)), ("radius_m", float(radius)),
                            ("rotation_wxyz", quat), ("size_m", tuple(size)), ("stiffness", stiffness),
                            ("negative", negative), ("_matrix", quaternion_to_matrix(quat))):
            object.__setattr__(element, name, value)
        return element

    def moved(self, center_m) -> "MetaElement":
        """This element with its centre at ``center_m`` (metres)."""
        return MetaElement._derived(self.kind, tuple(float(v) for v in center_m), self.radius_m, self.rotation_wxyz,
                                    self.size_m, self.stiffness, self.negative)

    def transformed(self, scale: float, rotation_z_rad: float, translation_m) -> "MetaElement":
        """This element scaled about the origin, rotated about +Z, then translated.  Lengths
        (centre, radius, CAPSULE/PLANE/CUBE sizes) scale; ELLIPSOID stretch factors do not."""
        c, s = math.cos(rotation_z_rad), math.sin(rotation_z_rad)
        rot_z = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        center = rot_z @ (np.asarray(self.center_m) * scale) + np.asarray(translation_m, dtype=float)
        half = 0.5 * rotation_z_rad
        quat = quaternion_multiply((math.cos(half), 0.0, 0.0, math.sin(half)), self.rotation_wxyz)
        size = self.size_m if self.kind == "ELLIPSOID" else tuple(x * scale for x in self.size_m)
        return MetaElement._derived(self.kind, tuple(float(v) for v in center), self.radius_m * scale, quat, size,
                                    self.stiffness, self.negative)

    def to_dict(self) -> dict:
        """Plain, JSON-ready form (used for the content hash and TOML files)."""
        return {
            "kind": self.kind,
            "center_m": list(self.center_m),
            "radius_m": self.radius_m,
            "rotation_wxyz": list(self.rotation_wxyz),
            "size_m": list(self.size_m),
            "stiffness": self.stiffness,
            "negative": self.negative,
        }


def pack_elements(elements) -> np.ndarray:
    """Elements as a (N, 20) float64 table for the C kernel, one row each:
    kind code, sign (±1), stiffness, 1/R, centre (3), rotation matrix row-major (9),
    size (3), R.  The C code reads the columns by these offsets (``clouds.c``)."""
    table = np.zeros((len(elements), 20), dtype=np.float64)
    for row, element in zip(table, elements):
        row[0] = KIND_CODES[element.kind]
        row[1] = -1.0 if element.negative else 1.0
        row[2] = element.stiffness
        row[3] = 1.0 / element.radius_m
        row[4:7] = element.center_m
        row[7:16] = element.rotation_matrix.reshape(-1)
        row[16:19] = element.size_m
        row[19] = element.radius_m
    return table
