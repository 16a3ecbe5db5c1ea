"""Twilight sky opposite the sun, single vs multiple scattering: docs/images/twilight-multiple-scattering.png.

The earth-clear atmosphere (ground albedo 0.15 as the default scene), the sun at −2°, −5°
and −10° (azimuth 258°, the default scene's), looking at the anti-solar azimuth: a 180°
wide, −3° … +30° high crop of the baked equirect (960×480, Blender's mapping).  Rows: single
scattering ("off") and the accurate multiple scattering at each sun.  One exposure per
sun (each column: its multiply-scattered sky's mean at middle grey), Reinhard x/(1 + x)
per channel, sRGB encoding.  Nothing is special-cased: the Earth's shadow (the dark
blue-grey band on the horizon) and the anti-twilight arch above it (the Belt of Venus,
pink) come from the physics of the bake.

    .venv/bin/python bench/twilight_image.py      # about a minute
"""
import os
import sys

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO not in sys.path:
    sys.path.insert(0, REPO)

from kernels import atmosphere, colour_space, common, sky  # noqa: E402

OUT = os.path.join(REPO, "docs", "images", "twilight-multiple-scattering.png")
WIDTH, HEIGHT = 960, 480
AZIMUTH_DEG = 258.0
ELEVATIONS = (-2.0, -5.0, -10.0)
TOP_DEG, BOTTOM_DEG = 30.0, -3.0


def crop(image):
    """The anti-solar half of the sky between BOTTOM_DEG and TOP_DEG elevation."""
    anti = sky.sun_direction(0.0, (AZIMUTH_DEG + 180.0) % 360.0)
    u, _ = sky.direction_to_equirect_uv(anti)
    centre = int(round(float(u) * WIDTH))
    columns = (centre + np.arange(-WIDTH // 4, WIDTH // 4)) % WIDTH
    row_top = int((90.0 - TOP_DEG) / 180.0 * HEIGHT)
    row_bottom = int((90.0 - BOTTOM_DEG) / 180.0 * HEIGHT)
    return image[row_top:row_bottom][:, columns]


def display(rgb, exposure):
    x = np.maximum(rgb * exposure, 0.0)
    mapped = x / (1.0 + x)
    encoded = np.where(mapped <= 0.0031308, 12.92 * mapped, 1.055 * np.power(mapped, 1.0 / 2.4) - 0.055)
    return np.clip(np.round(encoded * 255.0), 0, 255).astype(np.uint8)


def main():
    from PIL import Image, ImageDraw

    model = atmosphere.load_preset("earth-clear").with_ground_albedo(0.15)
    panels = {}
    for elevation in ELEVATIONS:
        sun = sky.sun_direction(elevation, AZIMUTH_DEG)
        for method in ("off", "accurate"):
            bake = sky.bake_equirect(model, sun, WIDTH, HEIGHT, multiple_scattering=method)
            panels[(elevation, method)] = crop(bake.image)
            print(f"sun {elevation:g}°, {method}: {bake.seconds:.2f} s, mean {bake.mean_luminance_cd_m2:.2f} cd/m²")
    weights = colour_space.luminance_weights("Linear Rec.709")
    exposure = {e: 0.18 / float((panels[(e, "accurate")] @ weights).mean()) for e in ELEVATIONS}
    label_height = 18
    tiles = []
    for method, title in (("off", "single scattering"), ("accurate", "multiple scattering (accurate)")):
        row = []
        for elevation in ELEVATIONS:
            tile = Image.fromarray(display(panels[(elevation, method)], exposure[elevation]))
            canvas = Image.new("RGB", (tile.width, tile.height + label_height), (0, 0, 0))
            canvas.paste(tile, (0, label_height))
            ImageDraw.Draw(canvas).text((4, 3), f"{title}, sun {elevation:g} deg, away from the sun",
                                        fill=(230, 230, 230))
            row.append(canvas)
        tiles.append(row)
    width = sum(t.width for t in tiles[0])
    height = sum(row[0].height for row in tiles)
    sheet = Image.new("RGB", (width, height))
    y = 0
    for row in tiles:
        x = 0
        for tile in row:
            sheet.paste(tile, (x, y))
            x += tile.width
        y += row[0].height
    with common.atomic_target(OUT, suffix=".png") as temporary:
        sheet.save(temporary, format="PNG")
    print(f"wrote {OUT} ({width}x{height})")


if __name__ == "__main__":
    main()
