"""What a pinhole camera sees of a cloud field: frustum culling, distance, voxels per cloud.

A :class:`PinholeCamera` (position, viewing direction, +Z up, horizontal field of view,
render size) decides for each cloud's world box whether any of it can be in the image
(:meth:`PinholeCamera.sees_box`: a box is culled only when all eight corners lie outside
the same side plane of the view frustum or behind the eye, a conservative test that never
culls a visible cloud), how far its nearest point is (:meth:`PinholeCamera.distance_to_box`,
for the far limit) and how far its nearest point in view is (:meth:`PinholeCamera.distance_in_view`),
from which :func:`kernels.scene_needs.cloud_voxel_size_m` gives voxels of about one pixel.
No bpy: the add-on builds the camera from the scene's (``skyaddon`` reads Blender's
camera), the CLI from ``--camera``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import scene_needs

FIELD_MIN_VOXELS_ACROSS = 8
"""A field cloud is never coarser than 1/8 of its extent.  A hero cloud keeps 32
(:data:`kernels.scene_needs.CLOUD_MIN_VOXELS_ACROSS`), but a field cloud that spans a
few pixels gains nothing from 32 voxels across: the pixel criterion rules instead."""


def _vector(value, field, length=3):
    try:
        array = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{field}: expected {length} numbers, got {value!r}") from None
    if array.shape != (length,) or not np.all(np.isfinite(array)):
        raise ValueError(f"{field}: expected {length} finite numbers, got {value!r}")
    return array


@dataclass(frozen=True)
class PinholeCamera:
    """A perspective camera: ``location_m``, unit ``forward`` and ``up`` (orthogonal),
    ``horizontal_fov_rad`` ∈ (0, π), ``resolution`` (width, height) in pixels and
    ``far_m``, the distance beyond which clouds are left out (the camera's clip end or a
    far limit)."""

    location_m: tuple
    forward: tuple
    up: tuple
    horizontal_fov_rad: float
    resolution: tuple
    far_m: float

    @classmethod
    def look_at(cls, location_m, target_m, horizontal_fov_rad, resolution=(960, 600),
                far_m=200000.0) -> "PinholeCamera":
        """A camera at ``location_m`` looking at ``target_m`` with +Z up (Blender's track-to)."""
        eye = _vector(location_m, "camera.location_m")
        forward = _vector(target_m, "camera.look_at_m") - eye
        norm = float(np.linalg.norm(forward))
        if norm == 0.0:
            raise ValueError("camera.look_at_m: must differ from camera.location_m")
        forward /= norm
        world_up = np.array([0.0, 0.0, 1.0])
        if abs(float(forward @ world_up)) > 0.999999:
            world_up = np.array([0.0, 1.0, 0.0])
        right = np.cross(forward, world_up)
        right /= np.linalg.norm(right)
        up = np.cross(right, forward)
        fov = float(horizontal_fov_rad)
        if not (0.0 < fov < math.pi):
            raise ValueError(f"camera.horizontal_fov_rad: must be in (0, π), got {horizontal_fov_rad!r}")
        width, height = (int(v) for v in resolution)
        if width < 1 or height < 1:
            raise ValueError(f"camera.resolution: must be positive, got {resolution!r}")
        far = float(far_m)
        if not far > 0.0:
            raise ValueError(f"camera.far_m: must be > 0, got {far_m!r}")
        return cls(tuple(eye), tuple(forward), tuple(up), fov, (width, height), far)

    @property
    def _axes(self):
        forward = np.asarray(self.forward)
        up = np.asarray(self.up)
        return forward, up, np.cross(forward, up)

    def _plane_normals(self):
        """Inward normals of the four side planes (through the eye)."""
        forward, up, right = self._axes
        half_x = 0.5 * self.horizontal_fov_rad
        width, height = self.resolution
        half_y = math.atan(math.tan(half_x) * height / width)
        normals = []
        for axis, half in ((right, half_x), (up, half_y)):
            c, s = math.cos(half), math.sin(half)
            normals.append(c * axis + s * forward)     # inside: dot ≥ 0 ... the −axis side plane
            normals.append(-c * axis + s * forward)
        return normals

    def sees_box(self, lo, hi) -> bool:
        """False only when the box [lo, hi] (world metres) is certainly outside the view:
        every corner behind the eye or outside one side plane (conservative)."""
        lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
        corners = np.array([[(lo, hi)[i >> k & 1][k] for k in range(3)] for i in range(8)])
        rel = corners - np.asarray(self.location_m)
        forward = self._axes[0]
        if np.all(rel @ forward <= 0.0):
            return False
        for normal in self._plane_normals():
            if np.all(rel @ normal < 0.0):
                return False
        return True

    def distance_to_box(self, lo, hi) -> float:
        """Distance (m) from the eye to the nearest point of the box (0 inside it)."""
        eye = np.asarray(self.location_m)
        nearest = np.clip(eye, np.asarray(lo, dtype=float), np.asarray(hi, dtype=float))
        return float(np.linalg.norm(nearest - eye))

    def distance_in_view(self, lo, hi) -> float:
        """Distance (m) from the eye to the nearest point of the box that lies inside the view
        frustum (the four side planes and in front of the eye); ``inf`` when none does.

        The box ∩ frustum is convex, so when the box's nearest point is not in the frustum the
        nearest point of the intersection lies on one of the frustum's bounding planes, all of
        which pass through the eye: for each, the box's section by the plane (a convex polygon)
        is clipped by the other half-spaces and its nearest point to the eye found in the
        plane."""
        lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
        eye = np.asarray(self.location_m)
        planes = [np.asarray(self._axes[0])] + [np.asarray(n) for n in self._plane_normals()]
        nearest = np.clip(eye, lo, hi)
        if all(float((nearest - eye) @ n) >= 0.0 for n in planes):
            return float(np.linalg.norm(nearest - eye))
        best = math.inf
        for index, normal in enumerate(planes):
            polygon = _box_section(lo - eye, hi - eye, normal)
            for other, half in enumerate(planes):
                if other != index and len(polygon):
                    polygon = _clip(polygon, half)
            if len(polygon):
                best = min(best, _distance_to_origin(polygon))
        return best

    def voxel_size_m(self, lo, hi, pixels_per_voxel: float = 1.0,
                     min_voxels_across: int = FIELD_MIN_VOXELS_ACROSS) -> float:
        """Voxel edge (m) of about ``pixels_per_voxel`` pixels at the nearest point of the box
        the camera sees (:meth:`distance_in_view`; the box's nearest point if none is in view,
        as for a cloud seen only in a reflection), :func:`kernels.scene_needs.cloud_voxel_size_m`."""
        extent = float(np.max(np.asarray(hi, dtype=float) - np.asarray(lo, dtype=float)))
        distance = self.distance_in_view(lo, hi)
        if not math.isfinite(distance):
            distance = self.distance_to_box(lo, hi)
        return scene_needs.cloud_voxel_size_m(
            extent, distance, self.horizontal_fov_rad, self.resolution[0],
            pixels_per_voxel=pixels_per_voxel, min_voxels_across=min_voxels_across)


_EDGES = [(a, b) for a in range(8) for b in range(8) if a < b and bin(a ^ b).count("1") == 1]


def _box_section(lo, hi, normal):
    """The convex polygon (k × 3, ordered) where the plane through the origin with ``normal``
    cuts the box [lo, hi]; empty when it misses."""
    corners = np.array([[(lo, hi)[i >> k & 1][k] for k in range(3)] for i in range(8)])
    side = corners @ normal
    points = []
    for a, b in _EDGES:
        if (side[a] <= 0.0) != (side[b] <= 0.0):
            t = side[a] / (side[a] - side[b])
            points.append(corners[a] + t * (corners[b] - corners[a]))
        elif side[a] == 0.0:
            points.append(corners[a])
    points.extend(corners[side == 0.0])
    if len(points) < 3:
        return np.zeros((0, 3))
    points = np.unique(np.round(np.array(points), 9), axis=0)
    if len(points) < 3:
        return np.zeros((0, 3))
    centre = points.mean(axis=0)
    u = points[0] - centre
    if not np.any(u):
        u = points[1] - centre
    u /= np.linalg.norm(u)
    v = np.cross(normal / np.linalg.norm(normal), u)
    angles = np.arctan2((points - centre) @ v, (points - centre) @ u)
    return points[np.argsort(angles)]


def _clip(polygon, normal):
    """Sutherland–Hodgman: the part of the convex ``polygon`` where x·normal ≥ 0."""
    out = []
    n = len(polygon)
    for i in range(n):
        p, q = polygon[i], polygon[(i + 1) % n]
        sp, sq = float(p @ normal), float(q @ normal)
        if sp >= 0.0:
            out.append(p)
        if (sp >= 0.0) != (sq >= 0.0):
            out.append(p + (sp / (sp - sq)) * (q - p))
    return np.array(out) if out else np.zeros((0, 3))


def _distance_to_origin(polygon):
    """Least distance from the origin, which lies in the polygon's plane outside it (the eye is
    outside the box whenever this is asked), to the polygon's edges."""
    n = len(polygon)
    if n == 1:
        return float(np.linalg.norm(polygon[0]))
    best = math.inf
    for i in range(n):
        p, q = polygon[i], polygon[(i + 1) % n]
        d = q - p
        length2 = float(d @ d)
        t = 0.0 if length2 == 0.0 else min(1.0, max(0.0, -float(p @ d) / length2))
        best = min(best, float(np.linalg.norm(p + t * d)))
    return best
