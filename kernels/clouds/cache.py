"""Content-hash cache of baked clouds: the same inputs never bake twice.

The key is the SHA-256 of a canonical JSON document holding everything that changes the
voxels: the (validated, placed) description, the voxel size, the seed, the kernel
version and this module's format version.  Floats are written with ``repr`` (shortest
round-trip form), so two descriptions hash equal exactly when their numbers are equal.
The backend is not part of the key: the C and NumPy paths compute the same function.
"""
from __future__ import annotations

import hashlib
import json
import os

from .. import KERNEL_VERSION

CLOUD_FORMAT_VERSION = 2
"""Bump when the density function or the file layout changes (invalidates caches).
2: billow erosion and the height profile (flat base) entered the density."""


def hash_document(description, voxel_size_m: float, seed: int) -> dict:
    return {
        "kind": "skyaddon.cloud",
        "format": CLOUD_FORMAT_VERSION,
        "kernel_version": KERNEL_VERSION,
        "voxel_size_m": float(voxel_size_m),
        "seed": int(seed),
        "description": description.to_dict(),
    }


def content_hash(description, voxel_size_m: float, seed: int) -> str:
    """Hex SHA-256 of the canonical JSON of a bake's inputs."""
    document = json.dumps(hash_document(description, voxel_size_m, seed), sort_keys=True,
                          separators=(",", ":"), ensure_ascii=True, allow_nan=False)
    return hashlib.sha256(document.encode("ascii")).hexdigest()


def default_cache_dir() -> str:
    """``$SKYADDON_CACHE_DIR/clouds`` or ``~/.cache/skyaddon/clouds``.  The add-on passes
    its own folder (bpy.utils.extension_path_user(..., "cache")) instead."""
    root = os.environ.get("SKYADDON_CACHE_DIR")
    if not root:
        root = os.path.join(os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "skyaddon")
    return os.path.join(root, "clouds")


def cached_path(cache_dir, digest: str) -> str:
    return os.path.join(cache_dir or default_cache_dir(), f"{digest}.vdb")
