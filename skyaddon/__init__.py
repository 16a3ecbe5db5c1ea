"""The Blender side of skyaddon: properties, panels, scene assembly and the batch CLI."""
