"""Aerial perspective in the Cycles scene (skyaddon.aerial), with tiny renders.

The card test: grey Lambertian cards 0.5, 2, 8 and 20 km away, lit by the baked sun and sky
(suns at 30° and 3°).  Rendered without the air, each card's pixels give L_card; with it,
they must be T·L_card + L_in of the kernel's exact segment integral
(``kernels.sky.aerial_perspective``) at each pixel's own direction and distance, within
the goal of 3 %.  The same scene proves that no material of the user's is edited, and
the sky around the cards is left as baked.  A cloud 20 km away is hazed by the air in front
of it and its dark side is no darker than that air; AUTO decides from the farthest visible
geometry against the tolerance.
"""
import importlib

import bpy
import mathutils
import numpy as np
import pytest

pytestmark = [pytest.mark.blender, pytest.mark.render]

from addon_helpers import addon_module, cloud_pixels, enable_addon, read_render_result  # noqa: E402
from aerial_cards import CAMERA, VIEW_AZIMUTH, card_pixels, card_scene, direction, pixel_rays  # noqa: E402

WIDTH, HEIGHT, SAMPLES = 96, 60, 8


def _material_fingerprint(material):
    tree = material.node_tree
    nodes = []
    for node in tree.nodes:
        values = []
        for socket in node.inputs:
            value = getattr(socket, "default_value", None)
            values.append((socket.identifier, tuple(value) if hasattr(value, "__len__") and not isinstance(value, str)
                           else value))
        nodes.append((node.bl_idname, node.name, tuple(values)))
    links = sorted((l.from_node.name, l.from_socket.identifier, l.to_node.name, l.to_socket.identifier)
                   for l in tree.links)
    return sorted(nodes), links


@pytest.fixture(scope="module", params=[30.0, 3.0], ids=["sun 30 deg", "sun 3 deg"])
def cards(request, tmp_path_factory):
    root = enable_addon()
    scene, grey, cards = card_scene(request.param, WIDTH, HEIGHT, SAMPLES)
    folder = tmp_path_factory.mktemp("aerial")
    before = _material_fingerprint(grey)
    bpy.ops.render.render(write_still=False, scene=scene.name)
    off = read_render_result(scene, str(folder / "off.exr"))
    decision = addon_module("skyaddon.aerial.scene").apply_aerial_perspective(scene)
    bpy.ops.render.render(write_still=False, scene=scene.name)
    on = read_render_result(scene, str(folder / "on.exr"))
    return {"root": root, "scene": scene, "grey": grey, "before": before, "cards": cards, "off": off, "on": on,
            "decision": decision, "sun": request.param}


def test_cards_are_T_times_L_plus_L_in_of_the_kernel_within_three_percent(cards):
    root, scene = cards["root"], cards["scene"]
    aerial = importlib.import_module(root.__name__ + ".kernels.sky.aerial")
    spectra = importlib.import_module(root.__name__ + ".kernels.spectra")
    weights = importlib.import_module(root.__name__ + ".kernels.colour_space").luminance_weights()
    atmosphere, sun, multiple = addon_module("skyaddon.aerial.scene").scene_atmosphere(scene)
    rays = pixel_rays(scene)
    wavelengths = spectra.default_wavelengths_nm(32)
    assert cards["decision"]["enabled"], cards["decision"]
    for distance, card in cards["cards"]:
        inside, t = card_pixels(rays, distance, card)
        assert inside.sum() >= 9, distance
        directions, lengths = rays[inside], t[inside]
        exact = aerial.aerial_perspective(atmosphere, wavelengths, CAMERA, directions, lengths, sun,
                                          multiple_scattering=multiple)
        index = np.arange(len(lengths))
        transmittance = exact.transmittance_rgb[index, index]
        inscatter = exact.inscattered_rgb[index, index]
        expected = (transmittance * cards["off"][inside] + inscatter).mean(axis=0)
        rendered = cards["on"][inside].mean(axis=0)
        luminance = expected @ weights
        assert abs(rendered @ weights / luminance - 1) < 0.03, (distance, rendered, expected)
        # Each channel against the card's luminance (a blue channel of a few % at sunset
        # cannot carry a relative error of its own).
        assert np.all(np.abs(rendered - expected) < 0.03 * luminance), (distance, rendered, expected)
        # And the air did something: the far cards changed by much more than the goal.
        if distance >= 8000.0:
            assert np.abs(rendered - cards["off"][inside].mean(axis=0)).max() > 0.2 * luminance


def test_the_sky_around_the_cards_is_left_as_baked(cards):
    rays = pixel_rays(cards["scene"])
    covered = np.zeros(rays.shape[:2], bool)
    for distance, card in cards["cards"]:
        covered |= card_pixels(rays, distance, card, margin=0.65)[0]
    off, on = cards["off"][~covered], cards["on"][~covered]
    assert np.max(np.abs(on - off)) <= 1e-4 * off.max()


def test_no_user_material_is_edited(cards):
    assert _material_fingerprint(cards["grey"]) == cards["before"]
    for _distance, card in cards["cards"]:
        assert [m.name for m in card.data.materials] == [cards["grey"].name]
    # What the add-on made is its own: the compositor group and the table images carry its role.
    role = addon_module("skyaddon.properties").ROLE_KEY
    assert cards["scene"].compositing_node_group.get(role) == "aerial_compositor"
    assert {m.name for m in bpy.data.materials} == {cards["grey"].name}


def test_auto_leaves_a_scene_a_few_hundred_metres_deep_without_air(cards):
    scene = cards["scene"]
    aerial_scene = addon_module("skyaddon.aerial.scene")
    near_card = cards["cards"][0][1]
    saved = near_card.matrix_world.copy()
    towards = -np.array(near_card.matrix_world.to_3x3().col[2])      # away from the camera
    near_card.matrix_world = mathutils.Matrix.LocRotScale(
        mathutils.Vector(CAMERA + 300.0 * towards), saved.to_quaternion(), None)   # the 35 m card at 300 m
    for _distance, card in cards["cards"][1:]:
        card.hide_render = True
    try:
        shallow = aerial_scene.decide(scene)
    finally:
        near_card.matrix_world = saved
        for _distance, card in cards["cards"]:
            card.hide_render = False
    deep = aerial_scene.decide(scene)
    assert shallow["mode"] == deep["mode"] == "AUTO"
    assert not shallow["enabled"] and 250.0 < shallow["farthest_m"] < 350.0, shallow
    assert 0.0 < shallow["haze"] < shallow["tolerance"], shallow
    assert deep["enabled"] and deep["haze"] > 0.5 and deep["farthest_m"] > 19000.0, deep
    off = aerial_scene.decide(scene, "OFF")
    assert not off["enabled"] and "Off" in off["reason"]


@pytest.mark.parametrize("lookup", ["slice", "whole table"])
def test_a_cloud_twenty_km_away_is_hazed_and_its_dark_side_is_not_black(tmp_path, lookup):
    """``slice``: a cloud's own material reads the table along the cloud's azimuth; ``whole
    table``: the same cloud without a slice (as a cloud baked after the last set-up) reads the
    whole camera table."""
    root = enable_addon()
    scene, _grey, cards = card_scene(10.0, WIDTH, HEIGHT, SAMPLES)
    for _distance, card in cards:
        bpy.data.objects.remove(card)
    towards = direction(VIEW_AZIMUTH, 2.5)
    clouds = addon_module("skyaddon.clouds")
    proxy = clouds.add_cloud(scene, preset="cumulus-humilis", location_m=tuple(CAMERA + 20000.0 * towards),
                             size_m=1600.0, seed=2, voxel_size_m=50.0)
    proxy.skyaddon_cloud.voxel_size_auto = False
    results = clouds.bake_and_apply_clouds(scene)
    scene.cycles.volume_bounces = 8
    scene.cycles.volume_biased = True
    scene.cycles.samples = 16
    bpy.ops.render.render(write_still=False, scene=scene.name)
    off = read_render_result(scene, str(tmp_path / "off.exr"))
    proxy_volume = bpy.data.objects[results[0]["volume_object"]]
    role = addon_module("skyaddon.properties").ROLE_KEY
    decision = addon_module("skyaddon.aerial.scene").apply_aerial_perspective(scene)
    assert decision["enabled"] and decision["clouds_hazed"] == 1
    if lookup == "whole table":
        del proxy_volume[addon_module("skyaddon.aerial.state").SLICE_KEY]
        clouds.apply_cloud_render_settings(scene)
    images = {n.image.get(role) for n in proxy_volume.active_material.node_tree.nodes
              if n.bl_idname == "ShaderNodeTexImage" and n.image is not None}
    assert images == ({"aerial_cloud_slice", "aerial_phases"} if lookup == "slice" else {"aerial_table", "aerial_phases"})
    bpy.ops.render.render(write_still=False, scene=scene.name)
    on = read_render_result(scene, str(tmp_path / "on.exr"))
    clear, weights, cloud = cloud_pixels(scene, [proxy_volume], off, tmp_path)
    assert cloud.sum() > 20
    aerial = importlib.import_module(root.__name__ + ".kernels.sky.aerial")
    spectra = importlib.import_module(root.__name__ + ".kernels.spectra")
    atmosphere, sun, multiple = addon_module("skyaddon.aerial.scene").scene_atmosphere(scene)
    rays = pixel_rays(scene)[cloud]
    low, high = np.array(results[0]["bounds_min_m"]), np.array(results[0]["bounds_max_m"])
    with np.errstate(divide="ignore", invalid="ignore"):
        entry = np.nanmax(np.minimum((low - CAMERA) / rays, (high - CAMERA) / rays), axis=1)
    air = aerial.aerial_perspective(atmosphere, spectra.default_wavelengths_nm(32), CAMERA, rays, entry, sun,
                                    multiple_scattering=multiple)
    index = np.arange(len(entry))
    transmittance, inscatter = air.transmittance_rgb[index, index], air.inscattered_rgb[index, index]
    luminance = lambda image: image @ weights
    # The cloud's core (where it hides the sky most) is an opaque cloud seen through the air in
    # front of it: T·L_cloud + L_in, the cloud's light being the unhazed render's (15 %: the
    # noise of 16 samples on a few pixels of cloud, and the air's length measured to the
    # cloud's box, not to its scattering front).
    core = np.argsort(np.abs(luminance(off[cloud]) - luminance(clear[cloud])))[-max(5, cloud.sum() // 3):]
    expected = luminance(transmittance[core] * off[cloud][core] + inscatter[core]).mean()
    assert abs(luminance(on[cloud][core]).mean() / expected - 1) < 0.15, (luminance(on[cloud][core]).mean(), expected)
    assert luminance(on[cloud]).std() < 0.6 * luminance(off[cloud]).std()       # less contrast
    # Every cloud pixel is at least the air in front of it (or the sky, where the cloud is thin):
    # the shadowed side does not turn black.
    floor = np.minimum(luminance(inscatter), luminance(clear[cloud]))
    assert np.all(luminance(on[cloud]) > 0.8 * floor), (luminance(on[cloud]).min(), floor.min())
    darkest = np.argmin(luminance(off[cloud]))
    assert luminance(on[cloud])[darkest] > luminance(off[cloud])[darkest]


def test_setup_render_follows_the_panels_on_and_off_and_removes_what_it_made():
    enable_addon()
    scene, _grey, _cards = card_scene(30.0, 32, 20, 1)
    settings = scene.skyaddon
    role = addon_module("skyaddon.properties").ROLE_KEY
    ours = lambda: [i.name for i in bpy.data.images if str(i.get(role, "")).startswith("aerial_")]

    def compositor_role():
        group = scene.compositing_node_group
        return None if group is None else group.get(role)

    settings.aerial_perspective = "OFF"
    assert bpy.ops.skyaddon.setup_render() == {"FINISHED"}
    assert compositor_role() is None and settings.aerial_state.startswith("Off") and not ours()
    settings.aerial_perspective = "ON"
    assert bpy.ops.skyaddon.setup_render() == {"FINISHED"}
    assert compositor_role() == "aerial_compositor" and settings.aerial_state.startswith("On: ")
    assert ours()
    settings.aerial_perspective = "OFF"
    assert bpy.ops.skyaddon.setup_render() == {"FINISHED"}
    assert compositor_role() is None and settings.aerial_state.startswith("Off") and not ours(), ours()
