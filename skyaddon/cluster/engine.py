"""The only module that talks to Ray: connect, submit tasks with their dependencies, collect.

Why Ray (docs/BENCHMARKS.md has the measurements): a Ray task runs on its worker process's
*main thread*, one task per process at a time, so every ``bpy`` lives alone in its process
and is only ever called from the thread that imported it (a Dask worker runs tasks on a
thread-pool thread).  A worker process that dies (killed, out of memory: Ray's memory
monitor kills the largest task when a node passes 95 %) fails only its task, which Ray
re-runs on another worker process (``max_retries``); an exception is retried the same way
(``retry_exceptions``), so each frame has at most :data:`ATTEMPTS` attempts.  Tasks ask for
``num_cpus`` (the threads Cycles uses) and ``memory`` (bytes), so a node runs only as many
frames as it has cores and memory for, and a worker process is replaced after
:data:`TASKS_PER_WORKER_PROCESS` tasks (``--tasks-per-worker``) so Blender's memory never creeps
up over a long job.
Results (images, packed bakes) travel through Ray's object store; a task that takes another
task's result as an argument waits for it (the bake-first dependency).
"""
import os
import time

from . import remote

ATTEMPTS = 2                      # a frame that fails twice is reported, not retried again
TASKS_PER_WORKER_PROCESS = 10
BASE_TASK_BYTES = 512 * 1024 ** 2  # one bpy process with a scene loaded, before frame buffers


class EngineError(RuntimeError):
    """The cluster cannot be used; the message names the option."""


def _ray():
    try:
        import ray
    except ImportError:
        raise EngineError("--cluster: Ray is not installed in this Python "
                          "(pip install -r requirements.txt)") from None
    return ray


def local_workers(threads_per_worker, cores=None):
    """One worker per group of ``threads_per_worker`` cores (at least one)."""
    cores = cores or os.cpu_count() or 1
    return max(1, cores // max(1, int(threads_per_worker)))


class Cluster:
    """A connection to Ray: ``with Cluster("local", workers=2, threads=1) as cluster: ...``.

    ``address`` "local" starts a private Ray instance on this machine with
    ``workers × threads`` CPUs (stopped again on exit); any other value is the address of a
    running cluster's head (``HOST:6379``), which is joined and left running.
    """

    def __init__(self, address, *, workers=None, threads=1, addon_root, log=None, tasks_per_worker=None):
        if not isinstance(address, str) or not address.strip():
            raise EngineError("--cluster: expected 'local' or the head's HOST:PORT")
        self.address = address.strip()
        self.threads = max(1, int(threads))
        self.workers = workers
        self.tasks_per_worker = int(tasks_per_worker or TASKS_PER_WORKER_PROCESS)
        self.addon_root = addon_root
        self.log = log or (lambda line: None)
        self.ray = None
        self.startup_s = 0.0
        self.ledger = None

    def __enter__(self):
        ray = _ray()
        started = time.perf_counter()
        ray.cloudpickle.register_pickle_by_value(remote)
        # Ray's own notices (token authentication, usage statistics) are not the user's business;
        # its errors still print.
        common = dict(include_dashboard=False, log_to_driver=False, logging_level="error",
                      configure_logging=True)
        try:
            if self.address == "local":
                self.workers = self.workers or local_workers(self.threads)
                # A private instance: listening on the loopback address only, never on the network.
                ray.init(address="local", num_cpus=self.workers * self.threads, _node_ip_address="127.0.0.1",
                         **common)
            else:
                ray.init(address=self.address, **common)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise EngineError(f"--cluster: cannot connect to {self.address!r}: {' '.join(str(exc).split())}") from None
        self.ray = ray
        cpus = int(ray.cluster_resources().get("CPU", 0))
        if self.address != "local":
            self.workers = max(1, cpus // self.threads)
        if cpus < self.threads:
            self.__exit__(None, None, None)
            raise EngineError(f"--threads-per-worker: {self.threads} threads per frame, but the cluster has "
                              f"only {cpus} CPUs")
        self._task = ray.remote(num_cpus=self.threads, max_retries=ATTEMPTS - 1, retry_exceptions=True,
                                max_calls=self.tasks_per_worker)(remote.run_in_worker)
        self.ledger = ray.remote(num_cpus=0)(remote.Ledger).remote()
        self.startup_s = time.perf_counter() - started
        return self

    def __exit__(self, *exc):
        if self.ray is not None and self.ray.is_initialized():
            self.ray.shutdown()   # a local instance stops; a joined cluster keeps running
        return False

    def largest_node_memory_bytes(self):
        return max((node["Resources"].get("memory", 0) for node in self.ray.nodes() if node.get("Alive")),
                   default=0)

    def describe(self):
        return {"engine": "ray", "ray_version": self.ray.__version__, "address": self.address,
                "workers": self.workers, "threads_per_worker": self.threads,
                "tasks_per_worker": self.tasks_per_worker,
                "cluster_cpus": int(self.ray.cluster_resources().get("CPU", 0)),
                "nodes": sum(1 for node in self.ray.nodes() if node.get("Alive")),
                "startup_s": self.startup_s}

    def submit(self, entry, label, *args, memory_bytes=BASE_TASK_BYTES):
        """Run ``frame_task.<entry>(*args)`` on some worker; returns the ObjectRef.

        An ObjectRef among ``args`` (another task's result) makes this task wait for it.
        """
        return self._task.options(name=f"skyaddon {label}", memory=int(memory_bytes)).remote(
            self.addon_root, entry, self.ledger, label, *args)

    def results(self, refs):
        """Yield ``(ref, result, error)`` as tasks finish, in finishing order.

        ``error`` is a one-line reason (None on success) once Ray gave up on the task.
        """
        pending = list(refs)
        while pending:
            ready, pending = self.ray.wait(pending, num_returns=1)
            ref = ready[0]
            try:
                yield ref, self.ray.get(ref), None
            except self.ray.exceptions.RayError as exc:
                yield ref, None, error_line(self.ray, exc)

    def attempts(self):
        """The ledger's start events, grouped by task label."""
        grouped = {}
        for event in self.ray.get(self.ledger.events.remote()):
            grouped.setdefault(event["label"], []).append(event)
        return grouped


def error_line(ray, exc):
    """A one-line reason for a task Ray gave up on."""
    exceptions = ray.exceptions
    if isinstance(exc, exceptions.RayTaskError):
        cause = getattr(exc, "cause", None)
        if cause is not None:
            return " ".join(str(cause).split()) or type(cause).__name__
    if isinstance(exc, getattr(exceptions, "OutOfMemoryError", ())):
        return f"killed for memory {ATTEMPTS} times (Ray's memory monitor); lower the resolution or the workers"
    if isinstance(exc, (exceptions.WorkerCrashedError, getattr(exceptions, "NodeDiedError", ()))):
        return f"its worker process died {ATTEMPTS} times"
    text = " ".join(str(exc).split())
    return text.splitlines()[0][:500] if text else type(exc).__name__
