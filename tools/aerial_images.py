"""The README's side-by-side image of aerial perspective off and on.

Usage (from the repository root)::

    .venv/bin/python tools/aerial_images.py                 # → docs/images/aerial-perspective-on-off.png
    .venv/bin/python tools/aerial_images.py --size 240x150  # a quick look

Renders skyline-sunset and midday with the headless CLI (``python -m skyaddon render``) at
the preview level's samples and bounces, once with ``--aerial-perspective off`` and once
with the default ``auto`` (on for both scenes: their farthest geometry is kilometres away),
same seed, and puts the four PNGs side by side with a label each: off on the left, on on
the right.  Prints each render's aerial-perspective decision from its JSON report and the
machine load.
"""
import argparse
import io
import json
import os
import subprocess
import sys
import tempfile

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO not in sys.path:   # scripts in tools/, run as `python tools/aerial_images.py`
    sys.path.insert(0, REPO)

from kernels import common  # noqa: E402

OUT_PATH = os.path.join(REPO, "docs", "images", "aerial-perspective-on-off.png")
SCENES = ("skyline-sunset", "midday")
GAP = 6


def render(scene, mode, width, height, folder):
    """(PNG path, the report's aerial-perspective decision) of one CLI render."""
    out = os.path.join(folder, f"{scene}-{mode}")
    command = [sys.executable, "-m", "skyaddon", "render", "--scene", scene, "--quality", "preview",
               "--width", str(width), "--height", str(height), "--aerial-perspective", mode, "--out", out]
    subprocess.run(command, cwd=REPO, check=True, stdout=subprocess.DEVNULL)
    with open(os.path.join(out, f"{scene}.json"), encoding="utf-8") as handle:
        report = json.load(handle)
    return os.path.join(out, f"{scene}.png"), report["scene_needs"]["aerial_perspective"]


def compose(tiles, width, height):
    """PNG bytes: ``tiles`` [(path, label)] in rows of two, ``GAP`` px of white between."""
    from PIL import Image, ImageDraw, ImageFont
    rows = (len(tiles) + 1) // 2
    sheet = Image.new("RGB", (2 * width + GAP, rows * height + (rows - 1) * GAP), "white")
    font = ImageFont.load_default(size=max(10, height // 24))
    for index, (path, label) in enumerate(tiles):
        with Image.open(path) as image:
            tile = image.convert("RGB").resize((width, height))
        draw = ImageDraw.Draw(tile)
        draw.text((8, 6), label, fill="white", font=font, stroke_width=1, stroke_fill="black")
        sheet.paste(tile, ((index % 2) * (width + GAP), (index // 2) * (height + GAP)))
    buffer = io.BytesIO()
    sheet.save(buffer, format="PNG", optimize=True)
    return buffer.getvalue()


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--size", default="480x300", help="each render's size (default 480x300)")
    parser.add_argument("--out", default=OUT_PATH)
    args = parser.parse_args(argv)
    try:
        width, height = (int(v) for v in args.size.split("x"))
    except ValueError:
        parser.error(f"--size: expected WIDTHxHEIGHT, got {args.size!r}")
    load = ", ".join(f"{v:.1f}" for v in os.getloadavg())
    tiles = []
    with tempfile.TemporaryDirectory(prefix="skyaddon-aerial-images-") as folder:
        for scene in SCENES:
            for mode in ("off", "auto"):
                path, decision = render(scene, mode, width, height, folder)
                state = "on" if decision["enabled"] else "off"
                print(f"{scene}, --aerial-perspective {mode}: {state}, haze {decision.get('haze')}, "
                      f"farthest {decision.get('farthest_m')} m, clouds hazed {decision.get('clouds_hazed')}",
                      flush=True)
                label = f"{scene}: aerial perspective {state}" + (" (auto)" if mode == "auto" else "")
                tiles.append((path, label))
        common.write_bytes_atomic(args.out, compose(tiles, width, height))
    print(f"wrote {args.out} (load {load} before, {', '.join(f'{v:.1f}' for v in os.getloadavg())} after)")


if __name__ == "__main__":
    main()
