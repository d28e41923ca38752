"""Thread pools of the numeric libraries, bounded around the engine's many small solves.

OpenBLAS (numpy's and SciPy's) and OpenMP spin up one thread per core for every matrix product.
The engine's solves are small (a few thousand unknowns, many calls), so extra threads gain little
when the machine is idle and cost a lot when it is not: with another process on both cores, each
BLAS call waits for a thread that is not running (deformation transfer 30 s instead of 0.4 s).
Every stage therefore runs its numeric work inside ``bounded_threads()`` (or decorated with
``@bounded``): BLAS/OpenMP pools limited by threadpoolctl, OpenCV's pool set to the same count,
both restored afterwards. ``MM_THREADS`` (environment) overrides the default of one thread.
"""

from __future__ import annotations

import contextlib
import functools
import inspect
import os
import threading
from collections.abc import Callable, Iterator
from typing import TypeVar

DEFAULT_THREADS = 1
F = TypeVar("F", bound=Callable)

_controller = None
_lock = threading.Lock()


def engine_threads() -> int:
    """Threads a numeric step may use: ``MM_THREADS`` if set (>= 1), else DEFAULT_THREADS."""
    try:
        return max(1, int(os.environ.get("MM_THREADS", DEFAULT_THREADS)))
    except ValueError:
        return DEFAULT_THREADS


def _get_controller():
    """One threadpoolctl controller over the BLAS/OpenMP libraries the engine loads (found once:
    enumerating the loaded libraries costs ~2 ms, limiting through the controller ~15 us)."""
    global _controller
    with _lock:
        if _controller is None:
            import numpy  # noqa: F401  (their BLAS libraries must be loaded to be found)
            import scipy.linalg  # noqa: F401
            import scipy.sparse.linalg  # noqa: F401
            from threadpoolctl import ThreadpoolController

            _controller = ThreadpoolController()
        return _controller


@contextlib.contextmanager
def bounded_threads(n: int | None = None) -> Iterator[None]:
    """BLAS/OpenMP pools and OpenCV's pool limited to ``n`` threads (default engine_threads())."""
    n = engine_threads() if n is None else max(1, int(n))
    import cv2

    old_cv = cv2.getNumThreads()
    cv2.setNumThreads(n)
    try:
        with _get_controller().limit(limits=n):
            yield
    finally:
        cv2.setNumThreads(old_cv)


@contextlib.contextmanager
def bounded_blas(n: int | None = None) -> Iterator[None]:
    """BLAS/OpenMP pools only limited to ``n`` threads; OpenCV's pool is left as it is (changing it
    every frame rebuilds it, and the landmark model of a video stage keeps its own thread count)."""
    n = engine_threads() if n is None else max(1, int(n))
    with _get_controller().limit(limits=n):
        yield


def bounded(fn: F) -> F:
    """Decorator: run ``fn`` inside ``bounded_threads()``. A generator function is bounded while it
    computes each item, not while its caller holds the item (the limits are process-wide)."""
    if inspect.isgeneratorfunction(fn):

        @functools.wraps(fn)
        def generator(*args, **kwargs):
            it = fn(*args, **kwargs)
            while True:
                with bounded_threads():
                    try:
                        item = next(it)
                    except StopIteration as stop:
                        return stop.value
                yield item

        return generator  # type: ignore[return-value]

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with bounded_threads():
            return fn(*args, **kwargs)

    return wrapper  # type: ignore[return-value]


def current_limits() -> dict[str, int]:
    """{library internal API: threads} of the loaded BLAS/OpenMP libraries (for tests and bench)."""
    from threadpoolctl import threadpool_info

    return {f"{i['internal_api']}:{os.path.basename(i['filepath'])}": int(i["num_threads"]) for i in threadpool_info()}
