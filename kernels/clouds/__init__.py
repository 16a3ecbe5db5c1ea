"""Cloud kernel: metaball elements + turbulence + detail noise → sparse OpenVDB σt grids.

Public API (the add-on codes against these names):

* :class:`MetaElement` — one Blender-style meta element in world space (metres);
* :class:`CloudDescription`, :class:`NoiseSettings`, :class:`CloudMedium`,
  :class:`HeightProfile` (flat condensation base, height-dependent erosion) — a cloud;
* :func:`load_cloud_preset`, :func:`list_cloud_presets` — presets in a unit footprint,
  placed with ``CloudDescription.placed(center_m, size_m, rotation_z_rad)``;
* :func:`bake_cloud` → :class:`BakeResult` — writes (or reuses) ``<content_hash>.vdb``;
* :class:`BakeTooLarge` — the MemoryError a bake over its memory limit raises.

The density model is in :mod:`.field`, the noises in :mod:`.noise` and :mod:`.warp`,
the sparse layout in :mod:`.bricks`, the shifts that keep neighbouring volumes' boundary
planes apart in :mod:`.separation`; docs/NUMERICS.md ("Clouds") states every formula.
CLI: ``python -m kernels.clouds bake --preset cumulus-humilis --size 800 --voxel 8``.
May import NumPy, openvdb (``kernels.openvdb_module``) and the rest of ``kernels``; never
``bpy`` or the add-on (``skyaddon``, ``operators``).
"""
from .bake import DEFAULT_MEMORY_LIMIT_BYTES, BakeResult, bake_cloud
from .bricks import BakeTooLarge
from .description import CloudDescription, CloudMedium, NoiseSettings
from .elements import KINDS, MetaElement
from .field import sigma_t_per_m
from .profile import HeightProfile
from .presets import list_cloud_presets, load_cloud_preset, load_description_file

__all__ = [
    "BakeResult", "BakeTooLarge", "CloudDescription", "CloudMedium", "DEFAULT_MEMORY_LIMIT_BYTES",
    "HeightProfile", "KINDS", "MetaElement", "NoiseSettings", "bake_cloud", "list_cloud_presets",
    "load_cloud_preset", "load_description_file", "sigma_t_per_m",
]
