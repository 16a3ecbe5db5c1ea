"""What Ray ships by value to its worker processes: the task entry point and the ledger.

A worker process is a plain Python with the ``bpy`` module.  Ray runs each task on the
process's main thread, which is the only thread ``bpy`` is ever used from.  This module
therefore imports nothing of the add-on: :mod:`.engine` registers it with Ray's cloudpickle
*by value*, so a worker can unpickle :func:`run_in_worker` before any add-on code exists in
it.  The first task in a process loads the add-on as a real extension with the same loader
``python -m skyaddon`` uses (``skyaddon/batch_render.py``, read from the add-on folder
``SKYADDON_WORKER_ROOT`` or, by default, the driver's; one process of a machine at a time, as
enabling it syncs its bundled wheels into the user folder), then calls
``<extension>.skyaddon.cluster.frame_task.<entry>``; later tasks reuse the loaded add-on.

:class:`Ledger` is a tiny actor that records which worker started which task and when, so
the report can show every attempt of a frame, including one whose worker was killed.
"""

LOADER_MODULE = "skyaddon_cluster_loader"
ROOT_ENVIRONMENT_VARIABLE = "SKYADDON_WORKER_ROOT"
LEDGER_TIMEOUT_S = 30.0     # the longest a task waits for the ledger to record its start


def worker_identity():
    """Host name, process id and Ray's node and worker ids of the calling process."""
    import os
    import socket
    import ray
    context = ray.get_runtime_context()
    return {"host": socket.gethostname(), "pid": os.getpid(), "node_id": context.get_node_id(),
            "worker_id": context.get_worker_id()}


def _load_extension_locked(loader):
    """The add-on loaded in this worker process (once), one process of this machine at a time.

    Enabling the extension makes Blender sync its bundled wheels into the user folder's
    ``extensions/.local`` site-packages; two worker processes doing that at once in a fresh
    user folder (a new machine's first tasks) would import a half-extracted wheel.
    """
    import fcntl
    import os
    import bpy
    folder = bpy.utils.user_resource("EXTENSIONS", create=True)
    with open(os.path.join(folder, ".skyaddon-worker-load.lock"), "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)       # released when the file is closed
        return loader.load_extension()


def run_in_worker(addon_root, entry, ledger, label, *args):
    """Load the add-on in this worker (once) and return ``frame_task.<entry>(*args)``.

    The result dict gains ``worker`` (:func:`worker_identity`) and ``worker_timings_s``
    (``load_addon``: seconds spent loading the add-on in this call, 0 once loaded; ``task``:
    the whole call).
    """
    import importlib
    import importlib.util
    import os
    import sys
    import time
    started = time.perf_counter()
    identity = worker_identity()
    if ledger is not None:
        # Wait until the ledger holds the start: an actor call is sent asynchronously, so a
        # worker killed right after starting the task would otherwise leave no trace of it.
        import ray
        try:
            ray.get(ledger.started.remote(label, identity, time.time()), timeout=LEDGER_TIMEOUT_S)
        except ray.exceptions.GetTimeoutError:
            pass             # the record is late, not lost; never hold the frame up for it
    loader = sys.modules.get(LOADER_MODULE)
    if loader is None:
        folder = os.environ.get(ROOT_ENVIRONMENT_VARIABLE) or addon_root
        path = os.path.join(folder, "skyaddon", "batch_render.py")
        if not os.path.isfile(path):
            raise RuntimeError(f"worker {identity['host']}: no skyaddon at {folder!r}; check out the same "
                               f"commit there or set {ROOT_ENVIRONMENT_VARIABLE} before `ray start`")
        spec = importlib.util.spec_from_file_location(LOADER_MODULE, path)
        loader = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(loader)
        sys.modules[LOADER_MODULE] = loader
    root = _load_extension_locked(loader)
    module = importlib.import_module(root.__name__ + ".skyaddon.cluster.frame_task")
    load_seconds = time.perf_counter() - started
    try:
        result = getattr(module, entry)(*args)
    except Exception as exc:
        # The add-on's exception classes live in a module the driver may have loaded under
        # another name; a built-in exception with the one-line reason unpickles anywhere.
        text = " ".join(str(exc).split()) or type(exc).__name__
        raise RuntimeError(f"{identity['host']}:{identity['pid']}: {text}") from None
    result["worker"] = identity
    result["worker_timings_s"] = {"load_addon": load_seconds, "task": time.perf_counter() - started}
    return result


class Ledger:
    """Start events of the tasks of one job: ``[{"label", "worker", "started_unix_s"}]``."""

    def __init__(self):
        self._events = []

    def started(self, label, worker, started_unix_s):
        self._events.append({"label": label, "worker": worker, "started_unix_s": started_unix_s})

    def events(self):
        return list(self._events)
