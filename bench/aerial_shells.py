"""The two alternative aerial-perspective methods that bench/aerial_cycles.py measures against
the add-on's compositor (skyaddon/aerial): camera-ray "shells" driven by the kernel's camera
table (:func:`build_shells`), and a participating medium that Cycles' volume path tracer
renders (:func:`build_medium`).  Not part of the add-on (docs/TRADEOFFS_CYCLES.md says why).

Shells.

The air between the camera and the scene is rendered as K nested hollow spheres centred on
the camera, shell k spanning the distances d_k … d_{k+1} of the kernel's table
(:mod:`kernels.sky.aerial_table`).  Each shell is an emission–absorption volume whose
coefficients depend only on the ray's direction, looked up from the table image by the
direction (Geometry ▸ Incoming) and multiplied by each species' phase function:

    σ(dir)  = bilinear σ_k (RGB extinction of shell k along dir, m⁻¹)
    ε(dir)  = Σₛ Pₛ(cos γ)·bilinear εₛ,k (+ the multiple-scattering part), W·m⁻³·sr⁻¹

Constant along a ray, so Cycles' integration of the shell is exact (absorption e^{−σx} and
emission ε(1 − e^{−σx})/σ, checked against the closed form), whatever its step size, and
noise-free: there is no scattering event to sample.  The result at a surface a distance d
away is T(d)·L_surface + L_in(d) exactly as :meth:`AerialTable.lookup` computes it.

* Only camera rays see the air: the shells are visible to camera rays only, and their
  shader is a Mix Shader on Light Path ▸ Is Camera Ray (other rays that still carry a
  shell on their volume stack get no closure, and the SVM jumps over the lookups).  The
  scene's light (the sun lamp and the sky texture) already comes through the whole
  atmosphere, so lighting rays must not be attenuated again.
* The sky: a camera ray that reaches the world has crossed every shell, so the world shows
  camera rays (L_sky − L_in(D))/T(D) — the sky seen from the outer shell — and every other
  ray the plain sky.  T(D)·that + L_in(D) = L_sky.
* Clouds are volumes inside the shells: a camera ray accumulates the shells' haze in front
  of a cloud, the cloud, and the haze behind it, in order, and the cloud's own lighting
  (rays that are not camera rays) is untouched.

No user material is edited: the shells are objects of the add-on (``skyaddon_role``
"aerial_shell") in their own collection, with the add-on's material, and the world is the
add-on's Sky World.
"""
import math

import bpy
import bmesh
import numpy as np

ROLE_KEY = "skyaddon_role"
SHELL_ROLE = "aerial_shell"
COLLECTION_ROLE = "aerial"
MATERIAL_ROLE = "aerial_material"
IMAGE_ROLE = "aerial_table"
COLLECTION_NAME = "Aerial Perspective"
SHELL_GAP = 1e-4          # relative gap between neighbouring shells (coincident faces confuse the volume stack)
SPHERE_SEGMENTS = (96, 48)  # a face's centre is at most 1 − cos(π/96) = 0.05 % inside the sphere
PHASE_SAMPLES = 721       # phase table resolution in γ (0.25°)
STEP_RATE = 1000.0        # Cycles' largest material volume step rate


# --- the table as images ----------------------------------------------------------------------

def atlas_pixels(table):
    """(H, W, 4) float32 image, row 0 at the bottom (Blender's pixel order), and its layout.

    Tiles of A columns × V rows: tile column 0 holds σ (shells 0 … K−1) and T(D) (row K);
    tile column 1 + p holds part p's ε (shells) and L_in,p(D) (row K), phase-free.
    """
    sigma, emission = table.shell_coefficients()           # (V, A, K, 3), (V, A, K, P, 3)
    rows, columns, shells = table.shape
    parts = emission.shape[3]
    image = np.zeros((rows * (shells + 1), columns * (1 + parts), 4), dtype=np.float32)
    image[..., 3] = 1.0
    for k in range(shells + 1):
        band = slice(k * rows, (k + 1) * rows)
        first = sigma[:, :, k] if k < shells else table.transmittance_rgb[:, :, shells]
        image[band, 0:columns, :3] = first
        for p in range(parts):
            value = emission[:, :, k, p] if k < shells else table.parts_rgb[:, :, shells, p]
            image[band, (1 + p) * columns:(2 + p) * columns, :3] = value
    return image, {"rows": rows, "columns": columns, "shells": shells, "parts": parts}


def phase_pixels(phases):
    """(S, PHASE_SAMPLES, 4) float32: each species' phase Pₛ(γ) on a uniform γ grid (sr⁻¹)."""
    gamma = np.linspace(0.0, math.pi, PHASE_SAMPLES)
    image = np.zeros((max(1, len(phases)), PHASE_SAMPLES, 4), dtype=np.float32)
    image[..., 3] = 1.0
    for s, phase in enumerate(phases):
        image[s, :, :3] = phase(np.cos(gamma))[:, None]
    return image


def _image(name, pixels, role):
    """A float, non-colour image holding ``pixels`` (row 0 = bottom), packed into the file."""
    height, width = pixels.shape[:2]
    image = None
    for existing in bpy.data.images:
        if existing.get(ROLE_KEY) == role and existing.name.startswith(name):
            image = existing
            break
    if image is not None and tuple(image.size) != (width, height):
        bpy.data.images.remove(image)
        image = None
    if image is None:
        image = bpy.data.images.new(name, width, height, alpha=True, float_buffer=True, is_data=True)
        image[ROLE_KEY] = role
    image.colorspace_settings.name = "Non-Color"
    image.pixels.foreach_set(np.ascontiguousarray(pixels, dtype=np.float32).ravel())
    image.update()
    image.pack()
    return image


# --- node helpers -----------------------------------------------------------------------------

def _Nodes(tree):
    """The add-on's node-graph helper (skyaddon.aerial.nodes.Graph, as loaded with the add-on)
    with its shader-tree image lookup."""
    import sys
    nodes = next(module for name, module in sys.modules.items() if name.endswith(".skyaddon.aerial.nodes"))
    return nodes.Graph(tree, nodes.shader_texture)


def _direction_terms(n, sun_dir):
    """(view direction D, v, u, γ) from Geometry ▸ Incoming (which points back along the ray)."""
    geometry = n.nodes.new("ShaderNodeNewGeometry")
    direction = n.vmath("SCALE", geometry.outputs["Incoming"], scale=-1.0)
    x, y, z = n.separate(direction)
    # v = 0.5 + 0.5·sign(l)·sqrt(|l|/(π/2)), l = asin(z) (kernels.sky.aerial_table.v_of).
    latitude = n.math("ARCSINE", n.math("MINIMUM", n.math("MAXIMUM", z, -1.0), 1.0))
    root = n.math("SQRT", n.math("DIVIDE", n.math("ABSOLUTE", latitude), 0.5 * math.pi))
    v = n.math("MULTIPLY_ADD", n.math("MULTIPLY", n.math("SIGN", latitude), root), 0.5, 0.5)
    # u = |φ − φ_sun| wrapped to [0, π], / π (ping-pong of the difference with period 2π).
    phi = n.math("ARCTAN2", y, x)
    delta = n.math("PINGPONG", n.math("SUBTRACT", phi, math.atan2(sun_dir[1], sun_dir[0])), math.pi)
    u = n.math("DIVIDE", delta, math.pi)
    cos_gamma = n.vmath("DOT_PRODUCT", direction, tuple(float(c) for c in sun_dir))
    gamma = n.math("ARCCOSINE", n.math("MINIMUM", n.math("MAXIMUM", cos_gamma, -1.0), 1.0))
    return v, u, gamma


def _tile_vector(n, layout, v, u, tile_column, tile_row):
    """Image coordinates of (v, u) inside tile (column, row) of the atlas: texel centres of
    the V × A grid, so Linear interpolation is the table's bilinear interpolation."""
    rows, columns = layout["rows"], layout["columns"]
    width = columns * (1 + layout["parts"])
    height = rows * (layout["shells"] + 1)
    x = n.math("DIVIDE", n.math("ADD", n.math("MULTIPLY", u, columns - 1), tile_column * columns + 0.5), width)
    y = n.math("DIVIDE", n.math("ADD", n.math("MULTIPLY", v, rows - 1), tile_row * rows + 0.5), height)
    return n.combine(x, y)


def _emission_and_first(n, atlas, phase_image, layout, phase_count, v, u, gamma, tile_row):
    """(tile column 0 colour, Σₛ Pₛ(γ)·part_s + phase-free parts) at tile row ``tile_row``."""
    first = n.texture(atlas, _tile_vector(n, layout, v, u, 0, tile_row))
    total = None
    for p in range(layout["parts"]):
        value = n.texture(atlas, _tile_vector(n, layout, v, u, 1 + p, tile_row))
        if p < phase_count:
            x = n.math("DIVIDE", n.math("ADD", n.math("MULTIPLY", gamma, (PHASE_SAMPLES - 1) / math.pi), 0.5),
                       PHASE_SAMPLES)
            y = (p + 0.5) / phase_count
            phase = n.separate(n.texture(phase_image, n.combine(x, y)))[0]
            value = n.vmath("SCALE", value, scale=phase)
        total = value if total is None else n.vmath("ADD", total, value)
    return first, total


# --- the shells -------------------------------------------------------------------------------

def shell_material(name, atlas, phase_image, layout, phase_count, sun_dir, shell_index):
    """The emission–absorption material of shell ``shell_index`` (camera rays only)."""
    material = None
    for existing in bpy.data.materials:
        if existing.get(ROLE_KEY) == MATERIAL_ROLE and existing.get("skyaddon_shell") == shell_index:
            material = existing
            break
    if material is None:
        material = bpy.data.materials.new(name)
        material[ROLE_KEY] = MATERIAL_ROLE
        material["skyaddon_shell"] = shell_index
    tree = material.node_tree
    tree.nodes.clear()
    n = _Nodes(tree)
    v, u, gamma = _direction_terms(n, sun_dir)
    sigma, emission = _emission_and_first(n, atlas, phase_image, layout, phase_count, v, u, gamma, shell_index)
    coefficients = n.nodes.new("ShaderNodeVolumeCoefficients")
    n.link(sigma, coefficients.inputs["Absorption Coefficients"])
    coefficients.inputs["Scatter Coefficients"].default_value = (0.0, 0.0, 0.0)
    n.link(emission, coefficients.inputs["Emission Coefficients"])
    light_path = n.nodes.new("ShaderNodeLightPath")
    mix = n.nodes.new("ShaderNodeMixShader")
    n.link(light_path.outputs["Is Camera Ray"], mix.inputs["Fac"])
    n.link(coefficients.outputs[0], mix.inputs[2])
    output = n.nodes.new("ShaderNodeOutputMaterial")
    n.link(mix.outputs[0], output.inputs["Volume"])
    # The coefficients are constant along a ray, so one ray-marching step per shell is exact:
    # the largest step rate makes Cycles' biased integrator take one (step = rate × bounds / 10).
    material.cycles.volume_step_rate = STEP_RATE
    return material


def _sphere_mesh(name, inner_m, outer_m):
    """A closed mesh: the sphere of radius ``outer_m`` (normals out) and, when ``inner_m`` > 0,
    the sphere of radius ``inner_m`` with normals in; its interior is the shell between."""
    bm = bmesh.new()
    bmesh.ops.create_uvsphere(bm, u_segments=SPHERE_SEGMENTS[0], v_segments=SPHERE_SEGMENTS[1], radius=outer_m)
    if inner_m > 0:
        inner = bmesh.new()
        bmesh.ops.create_uvsphere(inner, u_segments=SPHERE_SEGMENTS[0], v_segments=SPHERE_SEGMENTS[1],
                                  radius=inner_m)
        bmesh.ops.reverse_faces(inner, faces=inner.faces)
        temporary = bpy.data.meshes.new(name + " inner")
        inner.to_mesh(temporary)
        inner.free()
        bm.from_mesh(temporary)
        bpy.data.meshes.remove(temporary)
    mesh = bpy.data.meshes.new(name)
    bm.to_mesh(mesh)
    bm.free()
    return mesh


def remove_shells():
    """Delete the add-on's shell objects, meshes and materials (nothing else)."""
    for obj in [o for o in bpy.data.objects if o.get(ROLE_KEY) == SHELL_ROLE]:
        mesh = obj.data
        bpy.data.objects.remove(obj)
        if mesh is not None and mesh.users == 0:
            bpy.data.meshes.remove(mesh)
    for material in [m for m in bpy.data.materials if m.get(ROLE_KEY) == MATERIAL_ROLE]:
        if material.users == 0:
            bpy.data.materials.remove(material)


def _collection(scene):
    for collection in bpy.data.collections:
        if collection.get(ROLE_KEY) == COLLECTION_ROLE:
            break
    else:
        collection = bpy.data.collections.new(COLLECTION_NAME)
        collection[ROLE_KEY] = COLLECTION_ROLE
    if collection not in scene.collection.children_recursive:
        scene.collection.children.link(collection)
    return collection


def build_shells(scene, table, camera_location_m, name_prefix="Aerial"):
    """(Re)build the shells for ``table`` around ``camera_location_m``; returns their objects."""
    remove_shells()
    atlas_array, layout = atlas_pixels(table)
    atlas = _image(f"{name_prefix} Table", atlas_array, IMAGE_ROLE)
    phase_image = _image(f"{name_prefix} Phases", phase_pixels(table.phases), IMAGE_ROLE + "_phase")
    collection = _collection(scene)
    nodes = table.distances_m
    objects = []
    for k in range(layout["shells"]):
        name = f"{name_prefix} Shell {k:02d}"
        inner = nodes[k] * (1.0 + SHELL_GAP) if k > 0 else 0.0
        mesh = _sphere_mesh(name, inner, nodes[k + 1])
        mesh.materials.append(shell_material(f"{name_prefix} Air {k:02d}", atlas, phase_image, layout,
                                             len(table.phases), table.sun_dir, k))
        obj = bpy.data.objects.new(name, mesh)
        obj[ROLE_KEY] = SHELL_ROLE
        obj.location = tuple(float(c) for c in camera_location_m)
        for attribute in ("visible_diffuse", "visible_glossy", "visible_transmission",
                          "visible_volume_scatter", "visible_shadow"):
            setattr(obj, attribute, False)
        obj.visible_camera = True
        obj.hide_select = True
        collection.objects.link(obj)
        objects.append(obj)
    return objects, atlas, phase_image, layout


def compensate_world(world, atlas, phase_image, layout, phase_count, sun_dir):
    """Make the world show camera rays the sky seen from the outer shell, (L − L_in(D))/T(D).

    The world's current colour output (the sky texture) is kept for every other ray.
    """
    tree = world.node_tree
    n = _Nodes(tree)
    background = next(node for node in tree.nodes if node.bl_idname == "ShaderNodeBackground")
    sky_socket = background.inputs["Color"].links[0].from_socket
    v, u, gamma = _direction_terms(n, sun_dir)
    transmittance, inscatter = _emission_and_first(n, atlas, phase_image, layout, phase_count, v, u, gamma,
                                                   layout["shells"])
    beyond = n.vmath("DIVIDE", n.vmath("MAXIMUM", n.vmath("SUBTRACT", sky_socket, inscatter), (0.0, 0.0, 0.0)),
                     n.vmath("MAXIMUM", transmittance, (1e-6, 1e-6, 1e-6)))
    # A Mix Shader between two Backgrounds, not a colour mix: Cycles' SVM jumps over the
    # branch whose weight is 0, so lighting rays and the world's importance map never
    # evaluate the lookups.
    camera_background = n.nodes.new("ShaderNodeBackground")
    camera_background.name = "Aerial Sky Background"
    n.link(beyond, camera_background.inputs["Color"])
    n.link(background.inputs["Strength"].default_value, camera_background.inputs["Strength"])
    light_path = n.nodes.new("ShaderNodeLightPath")
    mix = n.nodes.new("ShaderNodeMixShader")
    mix.name = "Aerial Sky Mix"
    n.link(light_path.outputs["Is Camera Ray"], mix.inputs["Fac"])
    n.link(background.outputs[0], mix.inputs[1])
    n.link(camera_background.outputs[0], mix.inputs[2])
    output = next(node for node in tree.nodes if node.bl_idname == "ShaderNodeOutputWorld")
    n.link(mix.outputs[0], output.inputs["Surface"])
    return mix


# --- the participating medium (method a) -----------------------------------------------------------

def _layer_density(n, altitude, layers):
    """Nodes of Bruneton's layered density clamp(e·exp(s·h) + l·h + c, 0, 1) at ``altitude``."""
    value = None
    for layer in reversed(layers):
        term = n.math("MULTIPLY_ADD", altitude, layer.linear_term_per_m, layer.constant_term)
        if layer.exp_term != 0.0:
            term = n.math("ADD", term, n.math("MULTIPLY", n.math("EXPONENT", n.math(
                "MINIMUM", n.math("MULTIPLY", altitude, layer.exp_scale_per_m), 50.0)), layer.exp_term))
        if value is None:
            value = term
        else:   # below the layer's limit this layer, above it the ones after
            below = n.math("LESS_THAN", altitude, layer.below_altitude_m)
            value = n.math("ADD", n.math("MULTIPLY", term, below), n.math("MULTIPLY", value, n.math("SUBTRACT", 1.0, below)))
    return n.math("MINIMUM", n.math("MAXIMUM", value, 0.0), 1.0)


def _phase_setup(node, phase):
    kind = phase.kind
    if kind == "rayleigh":
        node.phase = "RAYLEIGH"
    elif kind == "cornette_shanks":
        node.phase = "DRAINE"                    # Draine with alpha = 1 is Cornette-Shanks
        node.inputs["Anisotropy"].default_value = phase.g
        node.inputs["Alpha"].default_value = 1.0
    else:
        node.phase = "HENYEY_GREENSTEIN"
        node.inputs["Anisotropy"].default_value = getattr(phase, "g", 0.0) if kind == "henyey_greenstein" else 0.0


def build_medium(scene, atmosphere, optics, rgb_matrix, camera_location_m, radius_m, altitude_offset_m=0.0,
                 step_rate=0.05):
    """A sphere of air around the camera that scatters camera rays: each species' RGB
    coefficients (channel-lobe means of ``optics``' spectra with ``rgb_matrix``, as the
    kernel's RGB transmittance) times its height profile at the point, Rayleigh /
    Cornette-Shanks (Draine, alpha 1) / HG phases, lit by the scene's sun lamp and sky
    (Cycles samples both at every scattering event).  Returns the object."""
    remove_shells()
    weights = np.maximum(np.asarray(rgb_matrix), 0.0)
    weights = weights / weights.sum(axis=1, keepdims=True)
    material = bpy.data.materials.new("Aerial Medium")
    material[ROLE_KEY] = MATERIAL_ROLE
    tree = material.node_tree
    tree.nodes.clear()
    n = _Nodes(tree)
    geometry = tree.nodes.new("ShaderNodeNewGeometry")
    altitude = n.math("ADD", n.separate(geometry.outputs["Position"])[2], altitude_offset_m)
    camera_ray = tree.nodes.new("ShaderNodeLightPath").outputs["Is Camera Ray"]
    total = None
    scattering_index = {int(k): s for s, k in enumerate(optics.scattering_species)}
    for k, species in enumerate(atmosphere.species):
        density = n.math("MULTIPLY", _layer_density(n, altitude, species.density.layers), camera_ray)
        extinction = weights @ optics.extinction_per_m[k]
        scatter = weights @ optics.scattering_per_m[scattering_index[k]] if k in scattering_index else np.zeros(3)
        node = tree.nodes.new("ShaderNodeVolumeCoefficients")
        if k in scattering_index:
            _phase_setup(node, optics.phases[scattering_index[k]])
        n.link(n.vmath("SCALE", tuple(float(c) for c in scatter), scale=density), node.inputs["Scatter Coefficients"])
        n.link(n.vmath("SCALE", tuple(float(c) for c in np.maximum(extinction - scatter, 0.0)), scale=density),
               node.inputs["Absorption Coefficients"])
        node.inputs["Emission Coefficients"].default_value = (0.0, 0.0, 0.0)
        if total is None:
            total = node.outputs[0]
        else:
            add = tree.nodes.new("ShaderNodeAddShader")
            n.link(total, add.inputs[0])
            n.link(node.outputs[0], add.inputs[1])
            total = add.outputs[0]
    output = tree.nodes.new("ShaderNodeOutputMaterial")
    n.link(total, output.inputs["Volume"])
    material.cycles.volume_step_rate = float(step_rate)
    mesh = _sphere_mesh("Aerial Medium", 0.0, radius_m)
    mesh.materials.append(material)
    obj = bpy.data.objects.new("Aerial Medium", mesh)
    obj[ROLE_KEY] = SHELL_ROLE
    obj.location = tuple(float(c) for c in camera_location_m)
    for attribute in ("visible_diffuse", "visible_glossy", "visible_transmission", "visible_volume_scatter",
                      "visible_shadow"):
        setattr(obj, attribute, False)
    _collection(scene).objects.link(obj)
    return obj
