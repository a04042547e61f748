"""A view's work shared over cores: thread pools kept between views, BLAS on one thread.

``cv2.remap``, OpenCV's detectors, onnxruntime and BLAS release the GIL, so independent
pieces of a view (its tiles, the matcher's blocks of rows) on threads of their own run on
cores of their own. Each piece runs on one thread, so the results are those of one core
(``FeatureConfig.threads`` changes the time, never the features or the matches). BLAS is
held to one thread meanwhile: OpenBLAS's own threads spin on a core for a while after a
call they shared, and so took a core from the next view's tiles (``tools/bench_features.py``).
"""

from __future__ import annotations

import functools
import itertools
import os
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any, TypeVar

__all__ = ["blas_threads", "pool", "split_map"]

_PREFIX = "topo-nav-view"  # the pools' thread names
T = TypeVar("T")
R = TypeVar("R")


@functools.lru_cache(maxsize=4)
def pool(workers: int) -> ThreadPoolExecutor:
    """The threads a view's pieces run on, one pool per size, kept for the next view."""
    return ThreadPoolExecutor(int(workers), thread_name_prefix=_PREFIX)


if hasattr(os, "register_at_fork"):  # a forked child has none of its parent's threads
    os.register_at_fork(after_in_child=pool.cache_clear)


def split_map(fn: Callable[[Sequence[T]], list[R]], items: Sequence[T], workers: int) -> list[R]:
    """``fn`` over ``workers`` consecutive runs of ``items`` at once; the results in order.

    One run a thread (not one item), so that many small items cost one hand-over each.
    Called from one of the pool's own threads it runs them there, one after another: a
    run waiting on runs queued behind it would wait for ever.
    """
    workers = max(1, min(int(workers), len(items)))
    if workers == 1 or threading.current_thread().name.startswith(_PREFIX):
        return fn(items)
    bounds = [len(items) * k // workers for k in range(workers + 1)]
    runs = [items[s:e] for s, e in itertools.pairwise(bounds)]
    return [r for part in pool(workers).map(fn, runs) for r in part]


@functools.lru_cache(maxsize=1)
def _blas_controller() -> Any:
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


def blas_threads(threads: int = 1) -> Any:
    """A context in which BLAS runs on ``threads`` threads: the matcher's products are
    small, and two BLAS threads on a busy 2-core machine waited on each other for 20 times
    the one-thread time (``tools/bench_features.py``); the matches do not depend on it."""
    return _blas_controller().limit(limits=int(threads), user_api="blas")
