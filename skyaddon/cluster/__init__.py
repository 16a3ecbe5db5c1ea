"""Rendering the frames of one request across the processes and machines of a Ray cluster.

What it holds, one concept per module:

* :mod:`.plan`: the frames of a request, each frame's request hash, and which frames a
  ``--resume`` may skip (no ``bpy``, no Ray);
* :mod:`.bake_cache`: content-keyed bake files shipped between workers and installed into a
  cache folder under a lock, verified by SHA-256 (no ``bpy``, no Ray; ``kernels.common``);
* :mod:`.progress`: the one line per finished frame with the overall ETA;
* :mod:`.sky_plan`: a sequence's skies planned by the driver with the serial run's own plan
  (``sky.time_lapse``), its bakes made by tasks, each frame's part of the plan for its task;
* :mod:`.ms_tables`: the sky's multiple-scattering tables a job reads, computed once by the
  driver and shipped like a bake;
* :mod:`.remote`: the functions Ray ships *by value* to its worker processes; they load the
  add-on there (``bpy`` in the worker's main thread) and call :mod:`.frame_task`.  It imports
  nothing of the add-on, so a worker can unpickle it before the add-on is loaded;
* :mod:`.frame_task`: what a worker runs: bake a shared sky or cloud set, render one frame
  (the pipeline's stages for a single frame, a sequence's frame replaying the driver's sky
  plan), both returning plain data and file bytes;
* :mod:`.engine`: the only module that talks to Ray (connect, submit, retries, collect);
* :mod:`.driver`: ``skyaddon render --cluster`` (called by :mod:`..cli`): plan, schedule,
  write outputs atomically, assemble the report.

May import: the standard library, :mod:`ray` (only :mod:`.engine` and :mod:`.remote`, and
only when a cluster is used), ``kernels``, and the add-on's ``pipeline``, ``sky`` and
``paths`` (only :mod:`.frame_task`, :mod:`.sky_plan`, :mod:`.ms_tables`, which also reads
``aerial.scene``'s wavelength count, and :mod:`.driver`).  Only ``cli`` imports this package,
and only for ``--cluster``, so the add-on works without Ray installed.
"""
