"""``python -m skyaddon render ...`` with the ``bpy`` module (Blender as a Python module).

Run from the repository root.  Python imports this inner folder as a top-level package
``skyaddon``, where the add-on's relative imports (``from ..kernels import sky``) cannot
work, so nothing of the add-on is used from here: the repository is loaded as a real
extension first (:func:`skyaddon.batch_render.load_extension`, the way Blender loads an
installed extension), then its ``cli.main`` runs, the same code as ``blender -c skyaddon``.
"""
import sys

from .batch_render import run_cli


def main(argv=None):
    return run_cli(sys.argv[1:] if argv is None else argv)


if __name__ == "__main__":
    sys.exit(main())
