"""skyaddon kernels: the physics, as pure functions over NumPy arrays.

Nothing in this package imports ``bpy``; it runs (and is tested) with plain Python,
NumPy and colour-science.  Units are SI throughout and stated in names or docstrings.
"""

KERNEL_VERSION = "0.1.0"
