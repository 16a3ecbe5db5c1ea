"""The check after Blender opens a baked VDB, shared by single clouds (:mod:`.bake`) and
cloud fields (:mod:`.fields`).  Imports only ``kernels.clouds.vdb_io`` (the grid's name)."""
from ...kernels.clouds import vdb_io


def check_grids_load(volume, path):
    """After Blender opens the VDB: its density grid must load (a truncated file keeps its
    header and metadata, so the volume "loads" but its grid does not, and the cloud
    silently renders as empty space)."""
    volume.grids.load()
    grid = next((g for g in volume.grids if g.name == vdb_io.GRID_NAME), None)
    if grid is None or not grid.load():
        reason = volume.grids.error_message or ("no density grid" if grid is None else "its voxels do not load")
        raise RuntimeError(f"clouds: Blender could not load {path}: {reason}; delete it and bake again")
