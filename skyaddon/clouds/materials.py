"""Cloud materials: the Cycles volume shader of a baked cloud (physical, or the emissive preview).

With σt(x) the grid value in m⁻¹ and ϖ the single-scattering albedo:

* "MIE": σs = ϖ·σt into a Volume Scatter with Cycles' Mie phase (an HG + Draine fit for
  water droplets of the preset's diameter, ~20 µm; Jendersie & d'Eon 2023, "An
  Approximate Mie Scattering Function for Fog and Cloud Rendering") and σa = (1 − ϖ)·σt
  into a Volume Absorption (Color black, so its coefficient is the density itself);
* "HG": a Principled Volume with Density 1, Color = ϖ, Absorption Color black, which
  makes σt equal the grid value (Cycles' Principled Volume closure: σs = Density·Color,
  σa = Density·(1 − Color)·(1 − Absorption Color); Blender source,
  intern/cycles/kernel/svm/closure.h) and a Henyey–Greenstein lobe g.  A medium whose
  ``phase_function`` is "hg" (ice: cirrus, g = 0.75, kernels/clouds/cloud_types.py) always
  gets this one, whatever the scene's phase setting.

The emissive fast preview, a self-lit approximation, adds volume emission
ε = ϖ·σt·k·(E_sun·c_sun/(4π) + L̄_sky), the in-scattered radiance of the unshadowed sun
and the mean sky scaled by k = EMISSIVE_SCALE = 0.2, and renders with one volume bounce;
how it compares with physically lit renders is measured in docs/NUMERICS.md ("Clouds:
the emissive fast preview").

With aerial perspective (:mod:`..aerial`) camera rays see each point of the cloud through
the air in front of it: its scattered light times the air's transmittance T and the air's
own light σt·L_in (:func:`_coefficients_shader`); lighting rays see the plain cloud.
"""
import json
import math
import os

import bpy

from ...kernels import clouds as cloud_kernel
from .. import convert, properties
from ..aerial import nodes as aerial_nodes
from ..aerial.state import SLICE_KEY, cloud_haze
from ..sky import baked_sky_record, find_sky_sun

VOLUME_ROLE = "cloud_volume"
FIELD_VOLUME_ROLE = "field_volume"
"""A cloud field's Volume objects (:mod:`.fields`), one per cloud, sharing a material per
medium and aerial-perspective slice (:func:`shared_field_material`)."""
MATERIAL_ROLE = "cloud_material"
# Kernel grid name (kernels.clouds contract) = Principled Volume's default attribute.
DENSITY_GRID = "density"

# Emissive preview: the share k of the unshadowed in-scattered radiance E_sun/(4π) + L̄_sky
# that the self-lit approximation emits (chosen in docs/NUMERICS.md, "Clouds: the
# emissive fast preview").
EMISSIVE_SCALE = float(os.environ.get("SKYADDON_EMISSIVE_SCALE", "0.2"))


def _sky_lighting(scene):
    """(E_sun·c_sun in W·m⁻², mean sky radiance in W·m⁻²·sr⁻¹) for the emissive preview."""
    sun_rgb = (0.0, 0.0, 0.0)
    sun = find_sky_sun()
    if sun is not None:
        sun_rgb = tuple(sun.data.energy * c for c in sun.data.color)
    record = baked_sky_record(scene)
    sky_y = 0.0 if record is None else convert.luminance_to_radiance(record["mean_luminance_cd_m2"])
    return sun_rgb, sky_y


def _math(tree, operation, a, b):
    node = tree.nodes.new("ShaderNodeMath")
    node.operation = operation
    for index, value in enumerate((a, b)):
        if isinstance(value, (int, float)):
            node.inputs[index].default_value = float(value)
        else:
            tree.links.new(value, node.inputs[index])
    return node.outputs[0]


def _vector(tree, operation, a, b=None, scale=None):
    node = tree.nodes.new("ShaderNodeVectorMath")
    node.operation = operation
    for index, value in enumerate((a, b)):
        if value is None:
            continue
        if isinstance(value, tuple):
            node.inputs[index].default_value = value
        else:
            tree.links.new(value, node.inputs[index])
    if scale is not None:
        if isinstance(scale, (int, float)):
            node.inputs["Scale"].default_value = float(scale)
        else:
            tree.links.new(scale, node.inputs["Scale"])
    return node.outputs["Vector"]


def _coefficients_shader(tree, density, medium, phase, emissive, sun_rgb, sky_y, transmittance, inscatter):
    """The cloud as one Volume Coefficients closure: scattering ϖσt·T, absorption σt·(1 − ϖT),
    emission σt·L_in (+ the emissive preview's glow ×T); T = 1, L_in = 0 without the air.

    One closure per branch keeps Cycles' closure budget (each volume closure of a shader
    reserves a volume stack's worth, 32, of the 64) with the two branches of a hazed
    material; the closure is the same medium as the Scatter + Absorption pair."""
    node = tree.nodes.new("ShaderNodeVolumeCoefficients")
    node.name = "Cloud Coefficients"
    if phase == "MIE":
        node.phase = "MIE"
        node.inputs["Diameter"].default_value = medium.droplet_diameter_um
    else:
        node.phase = "HENYEY_GREENSTEIN"
        node.inputs["Anisotropy"].default_value = medium.phase_g
    albedo = medium.albedo
    seen = transmittance if transmittance is not None else (1.0, 1.0, 1.0)
    scattering = _vector(tree, "SCALE", seen, scale=_math(tree, "MULTIPLY", density, albedo))
    # σt·(1 − ϖT) = σt − ϖσt·T
    absorption = _vector(tree, "SUBTRACT", _vector(tree, "SCALE", (1.0, 1.0, 1.0), scale=density), scattering)
    tree.links.new(scattering, node.inputs["Scatter Coefficients"])
    tree.links.new(absorption, node.inputs["Absorption Coefficients"])
    emission = None
    if emissive:
        glow = tuple(EMISSIVE_SCALE * (s / (4.0 * math.pi) + sky_y) for s in sun_rgb)
        emission = _vector(tree, "SCALE", _vector(tree, "MULTIPLY", glow, seen),
                           scale=_math(tree, "MULTIPLY", density, albedo))
    if inscatter is not None:
        air = _vector(tree, "SCALE", inscatter, scale=density)
        emission = air if emission is None else _vector(tree, "ADD", emission, air)
    if emission is not None:
        tree.links.new(emission, node.inputs["Emission Coefficients"])
    else:
        node.inputs["Emission Coefficients"].default_value = (0.0, 0.0, 0.0)
    return node.outputs[0]


def _cloud_shader(tree, density, medium, phase, emissive, sun_rgb, sky_y):
    """The cloud's volume closures without aerial perspective (an output socket)."""
    links = tree.links
    albedo = medium.albedo
    if phase == "MIE":
        scatter = tree.nodes.new("ShaderNodeVolumeScatter")
        scatter.name = "Cloud Scatter"
        scatter.phase = "MIE"
        scatter.inputs["Diameter"].default_value = medium.droplet_diameter_um
        scatter.inputs["Color"].default_value = (1.0, 1.0, 1.0, 1.0)
        links.new(_math(tree, "MULTIPLY", density, albedo), scatter.inputs["Density"])
        absorb = tree.nodes.new("ShaderNodeVolumeAbsorption")
        absorb.name = "Cloud Absorption"
        absorb.inputs["Color"].default_value = (0.0, 0.0, 0.0, 1.0)
        links.new(_math(tree, "MULTIPLY", density, 1.0 - albedo), absorb.inputs["Density"])
        out = _add(tree, scatter.outputs[0], absorb.outputs[0])
    else:
        principled = tree.nodes.new("ShaderNodeVolumePrincipled")
        principled.name = "Cloud Volume"
        principled.inputs["Color"].default_value = (albedo, albedo, albedo, 1.0)
        principled.inputs["Density"].default_value = 1.0
        principled.inputs["Density Attribute"].default_value = DENSITY_GRID
        principled.inputs["Anisotropy"].default_value = medium.phase_g
        principled.inputs["Absorption Color"].default_value = (0.0, 0.0, 0.0, 1.0)
        out = principled.outputs[0]
    if emissive:
        in_radiance = [EMISSIVE_SCALE * (s / (4.0 * math.pi) + sky_y) for s in sun_rgb]
        emission = tree.nodes.new("ShaderNodeEmission")
        emission.name = "Cloud Emission (preview)"
        emission.inputs["Color"].default_value = (*in_radiance, 1.0)
        links.new(_math(tree, "MULTIPLY", density, albedo), emission.inputs["Strength"])
        out = _add(tree, out, emission.outputs[0])
    return out


def _add(tree, a, b):
    node = tree.nodes.new("ShaderNodeAddShader")
    tree.links.new(a, node.inputs[0])
    tree.links.new(b, node.inputs[1])
    return node.outputs[0]


def _build_material(material, medium, phase, emissive, sun_rgb=(0, 0, 0), sky_y=0.0, haze=None):
    """(Re)build a cloud material's node tree; see the module docstring for the physics.

    ``haze``: the cloud's aerial perspective (:func:`..aerial.cloud_haze`), or None.  With it,
    camera rays see the cloud through the air in front of each of its points (the haze of
    :func:`..aerial.nodes.haze_along` at the point, from the cloud's slice of the table, or of
    :func:`..aerial.nodes.haze`, from the whole table, for a material that clouds at many
    azimuths share) and every other ray the plain cloud: a Mix Shader on Is Camera Ray, so
    lighting paths never evaluate the lookups.
    """
    tree = material.node_tree
    tree.nodes.clear()
    output = tree.nodes.new("ShaderNodeOutputMaterial")
    output.location = (600, 0)
    density = tree.nodes.new("ShaderNodeAttribute")
    density.name = "Density Grid"
    density.attribute_type = "GEOMETRY"
    density.attribute_name = DENSITY_GRID
    density.location = (-600, 0)
    if medium.phase_function == "hg":
        phase = "HG"   # ice crystals are not Mie droplets: their own Henyey–Greenstein g
    if haze is None:
        shader = _cloud_shader(tree, density.outputs["Fac"], medium, phase, emissive, sun_rgb, sky_y)
    else:
        shader = _coefficients_shader(tree, density.outputs["Fac"], medium, phase, emissive, sun_rgb, sky_y,
                                      None, None)
        graph = aerial_nodes.Graph(tree, aerial_nodes.shader_texture)
        position = tree.nodes.new("ShaderNodeNewGeometry").outputs["Position"]
        if "slice" in haze:
            transmittance, inscatter = aerial_nodes.haze_along(graph, position, haze["camera_m"], haze["layout"],
                                                               haze["slice"], haze["phases"])
        else:
            transmittance, inscatter = aerial_nodes.haze(graph, position, haze["camera_m"], haze["layout"],
                                                         haze["atlas"], haze["phases"])
        hazed = _coefficients_shader(tree, density.outputs["Fac"], medium, phase, emissive, sun_rgb, sky_y,
                                     transmittance, inscatter)
        light_path = tree.nodes.new("ShaderNodeLightPath")
        mix = tree.nodes.new("ShaderNodeMixShader")
        mix.name = "Aerial Perspective (camera rays)"
        tree.links.new(light_path.outputs["Is Camera Ray"], mix.inputs["Fac"])
        tree.links.new(shader, mix.inputs[1])
        tree.links.new(hazed, mix.inputs[2])
        shader = mix.outputs[0]
    tree.links.new(shader, output.inputs["Volume"])
    material["skyaddon_phase"] = phase
    material["skyaddon_emissive"] = bool(emissive)
    material["skyaddon_haze"] = haze is not None


def _medium_of(obj):
    data = obj.get("skyaddon_medium")
    if data:
        return cloud_kernel.CloudMedium(**json.loads(data))
    return cloud_kernel.CloudMedium()


def shared_field_material(obj):
    """The material of the field cloud ``obj``, shared by the field clouds of the same medium
    (``obj["skyaddon_medium"]``) and aerial-perspective slice (``obj[SLICE_KEY]``, none
    without aerial perspective); found or created, and assigned to ``obj``.  Its node tree is
    the caller's to (re)build."""
    medium, slice_name = obj.get("skyaddon_medium", ""), obj.get(SLICE_KEY, "")
    found = next((m for m in bpy.data.materials if m.get(properties.ROLE_KEY) == MATERIAL_ROLE
                  and m.get("skyaddon_medium") == medium and m.get("skyaddon_slice") == slice_name), None)
    if found is None:
        found = bpy.data.materials.new("Field Cloud")
        found[properties.ROLE_KEY] = MATERIAL_ROLE
        found["skyaddon_medium"] = medium
        found["skyaddon_slice"] = slice_name
    data = obj.data
    if not data.materials or data.materials[0] is not found:
        data.materials.clear()
        data.materials.append(found)
    return found


def apply_cloud_render_settings(scene, *, volume_clipping=None, emissive=None):
    """Set render clipping and the (emissive or physical, hazed when the scene has aerial
    perspective) material on the scene's cloud volumes; returns how many were updated.
    ``volume_clipping`` None keeps each volume's; ``emissive`` None the scene's setting."""
    if emissive is None:
        emissive = bool(getattr(getattr(scene, "skyaddon", None), "emissive_preview", False))
    sun_rgb, sky_y = _sky_lighting(scene) if emissive else ((0, 0, 0), 0.0)
    phase = scene.skyaddon.cloud_phase if hasattr(scene, "skyaddon") else "MIE"
    count = 0
    built = set()   # a field's clouds share materials: build each once
    for obj in scene.objects:
        role = obj.get(properties.ROLE_KEY)
        if obj.type != "VOLUME" or role not in (VOLUME_ROLE, FIELD_VOLUME_ROLE):
            continue
        if volume_clipping is not None:
            obj.data.render.clipping = volume_clipping
        material = shared_field_material(obj) if role == FIELD_VOLUME_ROLE else obj.active_material
        if (material is not None and material.get(properties.ROLE_KEY) == MATERIAL_ROLE
                and material.name not in built):
            _build_material(material, _medium_of(obj), phase, emissive, sun_rgb, sky_y, cloud_haze(scene, obj))
            built.add(material.name)
        count += 1
    for material in [m for m in bpy.data.materials if m.get(properties.ROLE_KEY) == MATERIAL_ROLE
                     and "skyaddon_slice" in m and m.users == 0]:
        bpy.data.materials.remove(material)   # a field material no cloud uses any more
    return count
