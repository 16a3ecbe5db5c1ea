"""What every skyaddon operator shares: a progress bar and one-line failure reports."""
import contextlib
import traceback

# The window manager's progress range; kernels report fractions in [0, 1].
_PROGRESS_STEPS = 1000


@contextlib.contextmanager
def progress_bar(context):
    """``window_manager.progress_*`` around long work; yields a ``progress(f, msg)``."""
    wm = context.window_manager
    wm.progress_begin(0, _PROGRESS_STEPS)
    last = {"step": -1}

    def progress(fraction, message=""):
        step = int(max(0.0, min(1.0, float(fraction))) * _PROGRESS_STEPS)
        if step != last["step"]:
            last["step"] = step
            wm.progress_update(step)

    try:
        yield progress
    finally:
        wm.progress_end()


def report_failure(operator, what, exc):
    """Report an exception as one ERROR line (the traceback goes to the console)."""
    traceback.print_exc()
    kind = "" if isinstance(exc, (ValueError, MemoryError, OSError)) else f"{type(exc).__name__}: "
    operator.report({"ERROR"}, f"{what} failed: {kind}{exc}")
    return {"CANCELLED"}
