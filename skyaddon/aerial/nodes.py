"""The aerial-perspective lookup as a node graph, for the compositor and for shader trees.

One graph, built by :func:`haze`, evaluates at a world position P what
:meth:`kernels.sky.aerial_table.AerialTable.lookup` evaluates for the direction and distance
from the camera C: with d = |P − C| and the view direction (P − C)/d,

* v = 0.5 + 0.5·sign(l)·√(|l|/(π/2)) with l = asin(dir_z), u = |φ − φ_sun|/π;
* the nodes k, k+1 around d (d_k = D·(k/K)^p) and f = (d − d_k)/(d_{k+1} − d_k);
* bilinear lookups (texel centres of the V × A grid of each tile, so an image's linear
  interpolation is the table's) of τ = −ln T and of each species' phase-free in-scatter
  at both nodes, each species times its phase Pₛ(γ) (a lookup in a small phase image);
* T = exp(−(τ_k + f·Δτ)), L = L_k + (L_{k+1} − L_k)·(1 − e^{−fΔτ} + εf)/(1 − e^{−Δτ} + ε),
  ε = 1e-6 (the ρ → 1 limit f without a branch; it shifts the weight by < 1e-6/Δτ).

``texture(image, uv)`` is the one tree-specific piece: an Image Texture node in a shader
tree, a Map UV node in the compositor.  Only ``ShaderNodeMath``/``VectorMath``/
``SeparateXYZ``/``CombineXYZ`` are used otherwise, which both trees accept.

Atlas layout (:func:`atlas_pixels`): tile column 0 holds τ, column 1 + p part p; tile row k
is distance node k; Blender's pixel rows run bottom-up, v upward.
"""
import math

import numpy as np

PHASE_SAMPLES = 721          # phase image resolution in γ (0.25°)
SLICE_SAMPLES = 128          # distances of a cloud's slice of the table
WEIGHT_EPSILON = 1e-6


def atlas_pixels(table):
    """(H, W, 4) float32 pixels (row 0 = bottom) of ``table``'s τ and parts, and the layout."""
    rows, columns, shells = table.shape
    tau = table.optical_depth_rgb()                      # (V, A, K+1, 3)
    parts = table.parts_rgb                              # (V, A, K+1, P, 3)
    count = parts.shape[3]
    pixels = np.zeros(((shells + 1) * rows, (1 + count) * columns, 4), dtype=np.float32)
    pixels[..., 3] = 1.0
    for k in range(shells + 1):
        band = slice(k * rows, (k + 1) * rows)
        pixels[band, :columns, :3] = tau[:, :, k]
        for p in range(count):
            pixels[band, (1 + p) * columns:(2 + p) * columns, :3] = parts[:, :, k, p]
    layout = {"rows": rows, "columns": columns, "shells": shells, "parts": count,
              "phases": len(table.phases), "max_distance_m": table.max_distance_m,
              "exponent": _exponent(table), "sun_dir": [float(c) for c in table.sun_dir],
              "width": pixels.shape[1], "height": pixels.shape[0]}
    return pixels, layout


def _exponent(table):
    """The exponent p of the table's nodes d_k = D·(k/K)^p (read back from the nodes)."""
    nodes = table.distances_m
    shells = nodes.size - 1
    if shells < 2:
        return 1.0
    return float(math.log(nodes[1] / nodes[-1]) / math.log(1.0 / shells))


def slice_pixels(table, azimuth_rad, samples=SLICE_SAMPLES):
    """(H, W, 4) float32 pixels of the table along one azimuth (:meth:`AerialTable.slice`):
    tile 0 holds τ = −ln T, tile 1 + p part p, each V rows (latitude, bottom-up) × J columns
    (distance, uniform in the node coordinate (d/D)^(1/p)); and the layout."""
    transmittance, parts = table.slice(azimuth_rad, samples)
    rows = transmittance.shape[0]
    count = parts.shape[2]
    pixels = np.zeros((rows, (1 + count) * samples, 4), dtype=np.float32)
    pixels[..., 3] = 1.0
    pixels[:, :samples, :3] = -np.log(np.maximum(transmittance, 1e-30))
    for p in range(count):
        pixels[:, (1 + p) * samples:(2 + p) * samples, :3] = parts[:, :, p]
    layout = {"rows": rows, "samples": samples, "parts": count, "phases": len(table.phases),
              "max_distance_m": table.max_distance_m, "exponent": _exponent(table),
              "sun_dir": [float(c) for c in table.sun_dir], "width": pixels.shape[1], "height": rows}
    return pixels, layout


def phase_pixels(phases):
    """(S, PHASE_SAMPLES, 4) float32: Pₛ(γ) in sr⁻¹ on a uniform γ grid, one row per species."""
    gamma = np.linspace(0.0, math.pi, PHASE_SAMPLES)
    pixels = np.zeros((max(1, len(phases)), PHASE_SAMPLES, 4), dtype=np.float32)
    pixels[..., 3] = 1.0
    for s, phase in enumerate(phases):
        pixels[s, :, :3] = phase(np.cos(gamma))[:, None]
    return pixels


class Graph:
    """Small helpers to add math nodes to a node tree (shader or compositor)."""

    def __init__(self, tree, texture):
        self.tree = tree
        self.nodes = tree.nodes
        self.links = tree.links
        self.texture = lambda image, uv: texture(self, image, uv)

    def link(self, value, socket):
        if isinstance(value, (int, float)):
            socket.default_value = float(value)
        elif isinstance(value, tuple):
            socket.default_value = value
        else:
            self.links.new(value, socket)

    def math(self, operation, a, b=None, c=None):
        node = self.nodes.new("ShaderNodeMath")
        node.operation = operation
        for index, value in enumerate((a, b, c)):
            if value is not None:
                self.link(value, node.inputs[index])
        return node.outputs[0]

    def vmath(self, operation, a, b=None, c=None, scale=None):
        node = self.nodes.new("ShaderNodeVectorMath")
        node.operation = operation
        for index, value in enumerate((a, b, c)):
            if value is not None:
                self.link(value, node.inputs[index])
        if scale is not None:
            self.link(scale, node.inputs["Scale"])
        return node.outputs["Value" if operation in ("DOT_PRODUCT", "LENGTH", "DISTANCE") else "Vector"]

    def separate(self, vector):
        node = self.nodes.new("ShaderNodeSeparateXYZ")
        self.link(vector, node.inputs[0])
        return node.outputs

    def combine(self, x, y, z=0.0):
        node = self.nodes.new("ShaderNodeCombineXYZ")
        for index, value in enumerate((x, y, z)):
            self.link(value, node.inputs[index])
        return node.outputs[0]

    def exp_negative(self, vector):
        """e^{−x} per component (Vector Math has a power, not an exponential)."""
        return self.vmath("POWER", (math.e, math.e, math.e), self.vmath("SCALE", vector, scale=-1.0))


def _tile_uv(g, layout, v, u, tile_column, tile_row):
    rows, columns = layout["rows"], layout["columns"]
    x = g.math("DIVIDE", g.math("MULTIPLY_ADD", u, columns - 1, tile_column * columns + 0.5), layout["width"])
    y = g.math("DIVIDE", g.math("ADD", g.math("MULTIPLY", v, rows - 1), g.math("MULTIPLY_ADD", tile_row, rows, 0.5)),
               layout["height"])
    return g.combine(x, y, 1.0)   # z: the Map UV node's coverage mask (1 = use the lookup)


def haze(g, position, camera_m, layout, atlas, phase_image, valid=None):
    """(T_rgb, L_in_rgb) sockets at world ``position`` for a camera at ``camera_m``.

    ``valid`` (a 0/1 socket, optional) sets the distance to 0 where it is 0 (the
    compositor's background pixels), which gives T = 1, L = 0.
    """
    relative = g.vmath("SUBTRACT", position, tuple(float(c) for c in camera_m))
    distance = g.vmath("LENGTH", relative)
    if valid is not None:
        distance = g.math("MULTIPLY", distance, valid)
    direction = g.vmath("NORMALIZE", relative)
    x, y, z = g.separate(direction)
    latitude = g.math("ARCSINE", g.math("MINIMUM", g.math("MAXIMUM", z, -1.0), 1.0))
    root = g.math("SQRT", g.math("DIVIDE", g.math("ABSOLUTE", latitude), 0.5 * math.pi))
    v = g.math("MULTIPLY_ADD", g.math("MULTIPLY", g.math("SIGN", latitude), root), 0.5, 0.5)
    sun = layout["sun_dir"]
    delta = g.math("PINGPONG", g.math("SUBTRACT", g.math("ARCTAN2", y, x), math.atan2(sun[1], sun[0])), math.pi)
    u = g.math("DIVIDE", delta, math.pi)
    cos_gamma = g.vmath("DOT_PRODUCT", direction, tuple(sun))
    gamma = g.math("ARCCOSINE", g.math("MINIMUM", g.math("MAXIMUM", cos_gamma, -1.0), 1.0))
    # Node index and fraction: j = K·(d/D)^(1/p), k = floor(j) in [0, K − 1].
    shells, far, exponent = layout["shells"], layout["max_distance_m"], layout["exponent"]
    scaled = g.math("MINIMUM", g.math("DIVIDE", distance, far), 1.0)
    index = g.math("MULTIPLY", g.math("POWER", scaled, 1.0 / exponent), shells)
    k = g.math("MINIMUM", g.math("FLOOR", index), shells - 1)
    near = g.math("MULTIPLY", g.math("POWER", g.math("DIVIDE", k, shells), exponent), far)
    far_node = g.math("MULTIPLY", g.math("POWER", g.math("DIVIDE", g.math("ADD", k, 1.0), shells), exponent), far)
    f = g.math("MINIMUM", g.math("MAXIMUM", g.math("DIVIDE", g.math("SUBTRACT", distance, near),
                                                              g.math("SUBTRACT", far_node, near)), 0.0), 1.0)
    k_next = g.math("ADD", k, 1.0)
    tau_near = g.texture(atlas, _tile_uv(g, layout, v, u, 0, k))
    tau_far = g.texture(atlas, _tile_uv(g, layout, v, u, 0, k_next))
    delta_tau = g.vmath("MAXIMUM", g.vmath("SUBTRACT", tau_far, tau_near), (0.0, 0.0, 0.0))
    transmittance = g.exp_negative(g.vmath("ADD", tau_near, g.vmath("SCALE", delta_tau, scale=f)))
    numerator = g.vmath("ADD", g.vmath("SUBTRACT", (1.0, 1.0, 1.0),
                                       g.exp_negative(g.vmath("SCALE", delta_tau, scale=f))),
                        g.vmath("SCALE", (WEIGHT_EPSILON,) * 3, scale=f))
    denominator = g.vmath("ADD", g.vmath("SUBTRACT", (1.0 + WEIGHT_EPSILON,) * 3, g.exp_negative(delta_tau)),
                          (0.0, 0.0, 0.0))
    weight = g.vmath("DIVIDE", numerator, denominator)
    inscatter = None
    for p in range(layout["parts"]):
        near_part = g.texture(atlas, _tile_uv(g, layout, v, u, 1 + p, k))
        far_part = g.texture(atlas, _tile_uv(g, layout, v, u, 1 + p, k_next))
        part = g.vmath("ADD", near_part, g.vmath("MULTIPLY", g.vmath("SUBTRACT", far_part, near_part), weight))
        if p < layout["phases"]:
            px = g.math("DIVIDE", g.math("MULTIPLY_ADD", gamma, (PHASE_SAMPLES - 1) / math.pi, 0.5), PHASE_SAMPLES)
            py = (p + 0.5) / layout["phases"]
            phase = g.separate(g.texture(phase_image, g.combine(px, py, 1.0)))[0]
            part = g.vmath("SCALE", part, scale=phase)
        inscatter = part if inscatter is None else g.vmath("ADD", inscatter, part)
    return transmittance, inscatter


def haze_along(g, position, camera_m, layout, image, phase_image):
    """(T_rgb, L_in_rgb) at world ``position`` from one azimuth's slice of the table
    (:func:`slice_pixels`): 2D lookups in (latitude, distance), the distance interpolated by
    the image between J = 128 samples of the table's own interpolation.  Cheaper than
    :func:`haze` (three table lookups, no node search) for a cloud, which spans a few degrees
    of azimuth, where the air's phase-free light changes by well under 1 %."""
    relative = g.vmath("SUBTRACT", position, tuple(float(c) for c in camera_m))
    distance = g.vmath("LENGTH", relative)
    direction = g.vmath("NORMALIZE", relative)
    z = g.separate(direction)[2]
    latitude = g.math("ARCSINE", g.math("MINIMUM", g.math("MAXIMUM", z, -1.0), 1.0))
    root = g.math("SQRT", g.math("DIVIDE", g.math("ABSOLUTE", latitude), 0.5 * math.pi))
    v = g.math("MULTIPLY_ADD", g.math("MULTIPLY", g.math("SIGN", latitude), root), 0.5, 0.5)
    gamma = g.math("ARCCOSINE", g.math("MINIMUM", g.math("MAXIMUM",
                                                           g.vmath("DOT_PRODUCT", direction, tuple(layout["sun_dir"])),
                                                           -1.0), 1.0))
    samples, rows = layout["samples"], layout["rows"]
    x = g.math("MULTIPLY", g.math("POWER", g.math("MINIMUM", g.math("DIVIDE", distance, layout["max_distance_m"]), 1.0),
                                  1.0 / layout["exponent"]), samples - 1)
    y = g.math("DIVIDE", g.math("MULTIPLY_ADD", v, rows - 1, 0.5), layout["height"])

    def tile(column):
        return g.combine(g.math("DIVIDE", g.math("ADD", x, column * samples + 0.5), layout["width"]), y, 1.0)

    transmittance = g.exp_negative(g.texture(image, tile(0)))
    inscatter = None
    for p in range(layout["parts"]):
        part = g.texture(image, tile(1 + p))
        if p < layout["phases"]:
            px = g.math("DIVIDE", g.math("MULTIPLY_ADD", gamma, (PHASE_SAMPLES - 1) / math.pi, 0.5), PHASE_SAMPLES)
            phase = g.separate(g.texture(phase_image, g.combine(px, (p + 0.5) / layout["phases"], 1.0)))[0]
            part = g.vmath("SCALE", part, scale=phase)
        inscatter = part if inscatter is None else g.vmath("ADD", inscatter, part)
    return transmittance, inscatter


def shader_texture(g, image, uv):
    """An Image Texture node (Linear, extend) at ``uv``: the lookup of shader trees."""
    node = g.nodes.new("ShaderNodeTexImage")
    node.image = image
    node.interpolation = "Linear"
    node.extension = "EXTEND"
    g.link(uv, node.inputs["Vector"])
    return node.outputs["Color"]


def compositor_texture(g, image, uv):
    """A Map UV node (bilinear) of an Image node at ``uv``: the lookup of the compositor."""
    source = None
    for node in g.nodes:
        if node.bl_idname == "CompositorNodeImage" and node.image == image:
            source = node
            break
    if source is None:
        source = g.nodes.new("CompositorNodeImage")
        source.image = image
    node = g.nodes.new("CompositorNodeMapUV")
    node.inputs["Interpolation"].default_value = "Bilinear"
    node.inputs["Extension X"].default_value = "Extend"
    node.inputs["Extension Y"].default_value = "Extend"
    g.link(source.outputs["Image"], node.inputs["Image"])
    g.link(uv, node.inputs["UV"])
    return node.outputs["Image"]
