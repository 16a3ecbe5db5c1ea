"""Builds a :class:`~.spec.SceneSpec` into a Blender scene: ground, city, camera, clouds.

Everything is generated (no external assets).  The sky and the sun lamp are not built
here: the pipeline bakes them with ``sky.bake_and_apply_sky`` from the
``scene.skyaddon`` settings this module fills in, exactly as the Bake Sky button would.
Clouds are added as metaball proxies with ``clouds.add_cloud``, the same call the
Add Cloud operator makes, and baked later by the pipeline.
"""
import math

import bpy
import mathutils
import numpy as np

from . import city as city_layout

COLLECTION_CITY = "Skyline"
GROUND_SIZE_M = 60000.0    # ground plane edge; 30 km to the edge puts the horizon gap below a pixel


def build_scene(spec, scene, *, with_clouds=True):
    """Populate ``scene`` (expected empty) from ``spec``; returns a summary dict."""
    apply_sky_settings(spec, scene)
    collection = _collection(scene, COLLECTION_CITY)
    layout = city_layout.layout_city(spec.city)
    _build_ground(spec, layout, collection)
    buildings = _build_buildings(spec, layout, collection)
    camera = _build_camera(spec, scene)
    clouds = _build_clouds(spec, scene) if with_clouds else []
    fields = _build_fields(spec, scene) if with_clouds else []
    return {
        "buildings": layout.building_count,
        "tallest_building_m": float(layout.heights_m.max()) if layout.building_count else 0.0,
        "city_extent_m": [float(v) for v in layout.extent_m],
        "camera": camera.name,
        "clouds": [obj.name for obj in clouds],
        "cloud_fields": [obj.name for obj in fields],
        "building_object": buildings.name,
        "city_bounds_m": world_bounds(buildings),
    }


def world_bounds(obj):
    """World-space axis-aligned bounds ``[[min x, y, z], [max x, y, z]]`` of a mesh object (m)."""
    # From the vertices, not obj.bound_box: that stays zero until a depsgraph evaluates it.
    mesh = obj.data
    local = np.empty(len(mesh.vertices) * 3)
    mesh.vertices.foreach_get("co", local)
    local = local.reshape(-1, 3)
    matrix = np.array(obj.matrix_world)
    world = local @ matrix[:3, :3].T + matrix[:3, 3]
    return [world.min(axis=0).tolist(), world.max(axis=0).tolist()]


def apply_sky_settings(spec, scene):
    """Copy the spec's sky and sun into ``scene.skyaddon`` (what the panel would set)."""
    settings = scene.skyaddon
    sky = spec.sky
    settings.sky_model = "PHYSICAL" if sky.model == "spectral" else "PREETHAM"
    if sky.atmosphere:
        settings.atmosphere_preset = sky.atmosphere
    multipliers = dict(sky.density_multipliers)
    fields = {"air": "air_density", "aerosol": "aerosol_density", "ozone": "ozone_density"}
    for species, value in multipliers.items():
        if species not in fields:
            raise ValueError(f"sky.density_multipliers.{species}: unknown species; "
                             f"expected one of {', '.join(sorted(fields))}")
        setattr(settings, fields[species], value)
    settings.turbidity = sky.turbidity
    settings.ground_albedo = sky.ground_albedo
    settings.altitude_m = sky.altitude_m
    settings.sun_source = "MANUAL"
    settings.sun_elevation_deg = sky.sun_elevation_deg
    settings.sun_azimuth_deg = sky.sun_azimuth_deg


def _collection(scene, name):
    collection = bpy.data.collections.new(name)
    scene.collection.children.link(collection)
    return collection


def _city_matrix(spec):
    """City-local → world: rotate about Z, then move to ``center_m``."""
    cx, cy = spec.city.center_m
    return (mathutils.Matrix.Translation((cx, cy, 0.0))
            @ mathutils.Matrix.Rotation(math.radians(spec.city.rotation_z_deg), 4, "Z"))


def _mesh_object(name, vertices, faces, collection, material, matrix=None):
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata([tuple(v) for v in vertices], [], [tuple(f) for f in faces])
    mesh.update()
    mesh.materials.append(material)
    obj = bpy.data.objects.new(name, mesh)
    if matrix is not None:
        obj.matrix_world = matrix
    collection.objects.link(obj)
    return obj


def _build_ground(spec, layout, collection):
    """Ground plane, the city's street level, raised block slabs and an optional river."""
    half = GROUND_SIZE_M / 2
    ground = _mesh_object("Ground", [(-half, -half, 0), (half, -half, 0), (half, half, 0), (-half, half, 0)],
                          [(0, 1, 2, 3)], collection, _diffuse_material("Ground", (0.16, 0.15, 0.12), 0.9))
    matrix = _city_matrix(spec)
    ex, ey = layout.extent_m
    # Streets: asphalt over the whole city footprint, 5 cm above the ground (no z-fighting).
    _mesh_object("Streets", [(-ex / 2, -ey / 2, 0.05), (ex / 2, -ey / 2, 0.05), (ex / 2, ey / 2, 0.05),
                             (-ex / 2, ey / 2, 0.05)], [(0, 1, 2, 3)], collection,
                 _diffuse_material("Asphalt", (0.045, 0.045, 0.05), 0.7), matrix)
    # Blocks: 20 cm kerb-high slabs, so the streets read as the gaps between them.
    slabs = np.column_stack([layout.blocks, np.zeros(len(layout.blocks)), np.full(len(layout.blocks), 0.2)])
    vertices, faces = city_layout.box_mesh(slabs)
    _mesh_object("Blocks", vertices, faces, collection,
                 _diffuse_material("Pavement", (0.25, 0.24, 0.22), 0.8), matrix)
    if spec.city.river_width_m > 0:
        # Between the camera and the city: a strip along the city's near (−Y) side.
        near = -ey / 2 - 40.0
        far = near - spec.city.river_width_m
        width = GROUND_SIZE_M / 2
        _mesh_object("River", [(-width, far, 0.1), (width, far, 0.1), (width, near, 0.1), (-width, near, 0.1)],
                     [(0, 1, 2, 3)], collection, _water_material(), matrix)
    return ground


def _build_buildings(spec, layout, collection):
    """All buildings in one mesh (one BVH instance renders faster than hundreds of objects)."""
    vertices, faces = city_layout.box_mesh(layout.boxes)
    obj = _mesh_object("Buildings", vertices, faces, collection,
                       _building_material(spec.city.lit_window_fraction), _city_matrix(spec))
    mesh = obj.data
    count = layout.building_count
    boxes = len(layout.boxes)
    owner = layout.building_of_box
    rng = np.random.default_rng(spec.city.seed + 1)
    # Façade tints between warm stone and cool grey, one per building (5 faces per box).
    warm = np.array([0.42, 0.36, 0.30])
    cool = np.array([0.30, 0.32, 0.35])
    mix = rng.uniform(0.0, 1.0, size=(count, 1))
    brightness = rng.uniform(0.6, 1.2, size=(count, 1))
    tint = np.clip((warm * mix + cool * (1 - mix)) * brightness, 0.0, 1.0)[owner]
    face_rgba = np.repeat(np.column_stack([tint, np.ones(boxes)]), 5, axis=0)
    colours = mesh.color_attributes.new("facade_color", "FLOAT_COLOR", "FACE")
    colours.data.foreach_set("color", face_rgba.astype(np.float32).ravel())
    building_random = mesh.attributes.new("building_random", "FLOAT", "FACE")
    building_random.data.foreach_set(
        "value", np.repeat(rng.uniform(0, 1, count)[owner], 5).astype(np.float32))
    # UVs in metres: walls u along the wall, v = height above ground (storeys line up
    # across tiers); roofs u, v = x, y (the shader puts no windows there).
    uv = np.zeros((boxes, 5, 4, 2))
    cx, cy, sx, sy, z0, z1 = layout.boxes.T
    wall_length = np.stack([sx, sy, sx, sy], axis=1)
    for wall in range(4):
        uv[:, wall, 0, 1] = z0
        uv[:, wall, 1, 0] = wall_length[:, wall]
        uv[:, wall, 1, 1] = z0
        uv[:, wall, 2, 0] = wall_length[:, wall]
        uv[:, wall, 2, 1] = z1
        uv[:, wall, 3, 1] = z1
    roof = vertices.reshape(boxes, 8, 3)[:, 4:8, :2]
    uv[:, 4] = roof
    layer = mesh.uv_layers.new(name="UVMap")
    layer.data.foreach_set("uv", uv.astype(np.float32).ravel())
    return obj


def _build_camera(spec, scene):
    cam = spec.camera
    data = bpy.data.cameras.new("Camera")
    data.lens = cam.focal_length_mm
    data.sensor_fit = "HORIZONTAL"
    data.sensor_width = cam.sensor_width_mm
    data.clip_start = 0.5
    data.clip_end = cam.clip_end_m
    obj = bpy.data.objects.new("Camera", data)
    location = mathutils.Vector(cam.location_m)
    direction = mathutils.Vector(cam.look_at_m) - location
    obj.matrix_world = mathutils.Matrix.LocRotScale(location, direction.to_track_quat("-Z", "Y"), None)
    scene.collection.objects.link(obj)
    scene.camera = obj
    return obj


def _build_clouds(spec, scene):
    from ..clouds import add_cloud
    clouds = []
    for cloud in spec.clouds:
        explicit = cloud.voxel_size_m > 0
        obj = add_cloud(scene, preset=cloud.preset, location_m=cloud.location_m, size_m=cloud.size_m,
                        seed=cloud.seed, voxel_size_m=cloud.voxel_size_m if explicit else None)
        # A scene file's voxel size is explicit; without one the voxels follow the
        # cloud's size on screen (kernels.scene_needs.cloud_voxel_size_m).
        obj.skyaddon_cloud.voxel_size_auto = not explicit
        clouds.append(obj)
    return clouds


def _build_fields(spec, scene):
    """Each ``[[fields]]`` entry: an empty spanning its region, made a cloud field."""
    from ..clouds import add_cloud_field
    fields = []
    for number, entry in enumerate(spec.fields):
        region = bpy.data.objects.new(f"Cloud Field {number + 1:02d}", None)
        region.empty_display_type = "CUBE"
        region.empty_display_size = 0.5
        region.location = (*entry.region_center_m, 0.0)
        region.scale = (entry.region_size_m[0], entry.region_size_m[1], 100.0)
        scene.collection.objects.link(region)
        second = entry.types[1] if len(entry.types) > 1 else ("", 0.5)
        fields.append(add_cloud_field(
            scene, region_object=region, cloud_type=entry.types[0][0], second_type=second[0],
            second_weight=second[1] / entry.types[0][1], coverage=entry.coverage, size_min_m=entry.size_min_m,
            size_max_m=entry.size_max_m, size_exponent=entry.size_exponent, spacing=entry.spacing,
            clustering=entry.clustering, shear_tilt_deg=entry.shear_tilt_deg,
            shear_azimuth_deg=entry.shear_azimuth_deg, base_altitude_m=entry.base_altitude_m, seed=entry.seed,
            voxel_size_auto=not entry.voxel_size_m > 0, voxel_size_m=entry.voxel_size_m or 40.0))
    return fields


# --- materials ----------------------------------------------------------------------------

def _new_material(name):
    material = bpy.data.materials.new(name)   # Blender 5.0 materials always have a node tree
    nodes = material.node_tree.nodes
    bsdf = nodes.get("Principled BSDF") or nodes.new("ShaderNodeBsdfPrincipled")
    return material, material.node_tree, bsdf


def _diffuse_material(name, colour, roughness):
    material, _tree, bsdf = _new_material(name)
    bsdf.inputs["Base Color"].default_value = (*colour, 1.0)
    bsdf.inputs["Roughness"].default_value = roughness
    return material


def _water_material():
    """Calm water: dark, smooth dielectric (IOR 1.33) that mirrors the sunset sky."""
    material, _tree, bsdf = _new_material("Water")
    bsdf.inputs["Base Color"].default_value = (0.01, 0.02, 0.025, 1.0)
    bsdf.inputs["Roughness"].default_value = 0.06
    bsdf.inputs["IOR"].default_value = 1.33
    return material


def _building_material(lit_window_fraction):
    """Façades from the ``facade_color`` attribute with a grid of glass windows.

    Windows are 3 m wide bays and 3.5 m storeys (about 70 % glass): a mask from the
    fractional parts of the metre UVs, zero on roofs (|N·z| > 0.5).  At twilight a
    random ``lit_window_fraction`` of windows glows warm (2700 K-ish tungsten tint).
    """
    material, tree, bsdf = _new_material("Building")
    nodes, links = tree.nodes, tree.links
    attribute = nodes.new("ShaderNodeAttribute")
    attribute.attribute_name = "facade_color"
    uv = nodes.new("ShaderNodeUVMap")
    uv.uv_map = "UVMap"
    split = nodes.new("ShaderNodeSeparateXYZ")
    links.new(uv.outputs["UV"], split.inputs["Vector"])

    def math_node(operation, a, b=None):
        node = nodes.new("ShaderNodeMath")
        node.operation = operation
        for index, value in enumerate((a, b)):
            if value is None:
                continue
            if isinstance(value, (int, float)):
                node.inputs[index].default_value = value
            else:
                links.new(value, node.inputs[index])
        return node.outputs[0]

    bay = math_node("GREATER_THAN", math_node("FRACT", math_node("DIVIDE", split.outputs["X"], 3.0)), 0.3)
    storey = math_node("GREATER_THAN", math_node("FRACT", math_node("DIVIDE", split.outputs["Y"], 3.5)), 0.35)
    geometry = nodes.new("ShaderNodeNewGeometry")
    normal = nodes.new("ShaderNodeSeparateXYZ")
    links.new(geometry.outputs["Normal"], normal.inputs["Vector"])
    is_wall = math_node("LESS_THAN", math_node("ABSOLUTE", normal.outputs["Z"]), 0.5)
    window = math_node("MULTIPLY", math_node("MULTIPLY", bay, storey), is_wall)

    colour_mix = nodes.new("ShaderNodeMix")
    colour_mix.data_type = "RGBA"
    links.new(window, colour_mix.inputs["Factor"])
    links.new(attribute.outputs["Color"], colour_mix.inputs["A"])
    colour_mix.inputs["B"].default_value = (0.02, 0.025, 0.03, 1.0)
    links.new(colour_mix.outputs["Result"], bsdf.inputs["Base Color"])
    roughness = nodes.new("ShaderNodeMapRange")
    links.new(window, roughness.inputs["Value"])
    roughness.inputs["To Min"].default_value = 0.85
    roughness.inputs["To Max"].default_value = 0.08
    links.new(roughness.outputs["Result"], bsdf.inputs["Roughness"])

    if lit_window_fraction > 0:
        # One random number per window: white noise of (bay index, storey index, building).
        cell = nodes.new("ShaderNodeCombineXYZ")
        links.new(math_node("FLOOR", math_node("DIVIDE", split.outputs["X"], 3.0)), cell.inputs["X"])
        links.new(math_node("FLOOR", math_node("DIVIDE", split.outputs["Y"], 3.5)), cell.inputs["Y"])
        building = nodes.new("ShaderNodeAttribute")
        building.attribute_name = "building_random"
        links.new(math_node("MULTIPLY", building.outputs["Fac"], 1000.0), cell.inputs["Z"])
        noise = nodes.new("ShaderNodeTexWhiteNoise")
        noise.noise_dimensions = "3D"
        links.new(cell.outputs["Vector"], noise.inputs["Vector"])
        lit = math_node("MULTIPLY", math_node("LESS_THAN", noise.outputs["Value"], lit_window_fraction), window)
        bsdf.inputs["Emission Color"].default_value = (1.0, 0.62, 0.32, 1.0)
        # ~15 cd/m² averaged over a window (a lit office seen from kilometres away, blinds and
        # interior included) in the sky's units: luminance / 683 lm/W (kernels/colour).
        links.new(math_node("MULTIPLY", lit, 0.022), bsdf.inputs["Emission Strength"])
    return material
