"""Monte-Carlo sweeps, one task per trial: a serial loop, or a Dask cluster.

A sweep maps a pure function over a list of tasks (each a picklable description of one
trial: its config and its seed) and returns the results in task order. The trial's
random numbers come from its own seed, never from the process that runs it, so the
results do not depend on where or in which order the tasks ran.

``workers == 1`` without a scheduler is a plain loop in this process and imports no
Dask. ``workers > 1`` starts a ``distributed.LocalCluster`` of that many single-threaded
worker processes on this machine; ``scheduler="tcp://HOST:PORT"`` sends the tasks to an
existing cluster. Dask is the optional extra ``topo-nav[sweep]``.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, TypeVar

import numpy as np

from ..errors import InputError
from ..files.atomic import atomic_file

T = TypeVar("T")
R = TypeVar("R")

#: Seconds to wait for an existing scheduler before giving up.
CONNECT_TIMEOUT_S = 5.0
#: The flag that names the extra, in the error when Dask is missing.
INSTALL_HINT = "pip install 'topo-nav[sweep]'"

#: Batches per worker that ``batch="auto"`` aims at (load balance against overhead).
AUTO_BATCHES = 16

_CACHE: dict[tuple[Any, ...], Any] = {}


def trial_rng(seed: int, index: int) -> np.random.Generator:
    """The generator of trial ``index`` of a sweep seeded ``seed``: the ``index``-th child
    of ``SeedSequence(seed)`` (the same as ``SeedSequence(seed).spawn(n)[index]``)."""
    if index < 0:
        raise ValueError(f"trial index must be >= 0, got {index}")
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(index,)))


def load_once(loader: Callable[..., T], *args: Any) -> T:
    """``loader(*args)``, computed once per process (a worker keeps what it loaded, e.g. a
    map, for its later tasks). ``loader`` must be importable by name, and ``args``
    hashable."""
    key = (loader.__module__, loader.__qualname__, *args)
    if key not in _CACHE:
        _CACHE[key] = loader(*args)
    return _CACHE[key]


def add_sweep_arguments(parser: Any, trials_csv: str | None, workers: int = 2) -> None:
    """Add a benchmark's ``--workers`` (alias ``--jobs``), ``--scheduler`` and
    ``--trials-csv`` (default ``trials_csv``) to an ``argparse`` parser."""
    parser.add_argument(
        "--workers",
        "--jobs",
        type=int,
        default=workers,
        help="processes of a local Dask cluster (1: serial)",
    )
    parser.add_argument(
        "--scheduler", default=None, help="an existing Dask cluster, tcp://HOST:PORT"
    )
    parser.add_argument(
        "--trials-csv",
        default=trials_csv,
        help="one row per trial (written unless --no-write)",
    )


def check_engine(workers: int, scheduler: str | None) -> None:
    """A one-line error for a ``--workers`` / ``--scheduler`` pair that cannot run."""
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise InputError(f"--workers must be a whole number >= 1, got {workers!r}")
    if scheduler is not None:
        if workers != 1:
            raise InputError("--workers starts a local cluster; give it or --scheduler, not both")
        if not scheduler.startswith(("tcp://", "tls://", "inproc://", "ws://", "wss://")):
            raise InputError(
                f"--scheduler must be an address like tcp://HOST:PORT, got {scheduler!r}"
            )


class Sweep:
    """Where the tasks of one or more sweeps run; a context manager.

    Parameters
    ----------
    workers : int
        1 (default): serial, in this process, no Dask. More: a local cluster of that many
        worker processes, one thread each.
    scheduler : str or None
        Address of an existing Dask scheduler (``tcp://HOST:PORT``); its workers run the
        tasks. Excludes ``workers > 1``.
    progress : bool
        Draw a bar on stderr while tasks finish (only on a terminal; off in ``--json``).
    """

    def __init__(self, workers: int = 1, scheduler: str | None = None, progress: bool = True):
        check_engine(workers, scheduler)
        self.workers = workers
        self.scheduler = scheduler
        self.progress = progress
        self._client: Any = None
        self._cluster: Any = None

    @property
    def serial(self) -> bool:
        """True when tasks run in this process (no Dask)."""
        return self.workers == 1 and self.scheduler is None

    def __enter__(self) -> Sweep:
        if not self.serial:
            self._client, self._cluster = _connect(self.workers, self.scheduler)
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        """Close the client, and the local cluster if this sweep started one."""
        client, cluster = self._client, self._cluster
        self._client = self._cluster = None
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()

    def describe(self) -> str:
        """Where tasks run, for reports: ``serial``, ``local Dask cluster, 2 worker
        processes``, ``Dask scheduler tcp://...``."""
        if self.serial:
            return "serial"
        if self.scheduler is not None:
            return f"Dask scheduler {self.scheduler}"
        return f"local Dask cluster, {self.workers} worker processes"

    def run(
        self,
        fn: Callable[..., R],
        tasks: Sequence[Any],
        *,
        common: Any = None,
        label: str = "sweep",
        keep: Callable[[int, R], Any] | None = None,
        batch: int | str = 1,
    ) -> list[Any]:
        """``[fn(task) for task in tasks]`` (``fn(common, task)`` when ``common`` is given),
        in task order, wherever this sweep runs.

        ``fn`` must be a pure function importable by name (or picklable) and its
        results picklable. ``common`` is shipped once to each worker (a world, a
        controller). ``keep(index, result)``, when given, sees each result in task
        order as soon as it and all before it are in (e.g. to write records to a log),
        and the list holds what it returns. A task's exception is raised here.

        ``batch`` tasks travel to a worker together (the results are the same): 1 for
        trials of a second or more; ``"auto"`` for trials of a few milliseconds, whose
        cost would otherwise be Dask's per-task overhead (about 16 batches per worker).
        """
        tasks = list(tasks)
        if self.serial:
            return list(self._serial(fn, tasks, common, label, keep))
        if self._client is None:
            raise RuntimeError("a distributed Sweep is used inside its 'with' block")
        if batch == "auto":
            batch = max(1, math.ceil(len(tasks) / (AUTO_BATCHES * self.worker_count())))
        if isinstance(batch, str) or batch < 1:
            raise ValueError(f"batch must be a positive whole number or 'auto', got {batch!r}")
        return self._distributed(fn, tasks, common, label, keep, batch)

    def worker_count(self) -> int:
        """Worker processes that run the tasks (1 when serial)."""
        if self._client is None:
            return 1
        return max(1, len(self._client.scheduler_info().get("workers", {})))

    def _serial(
        self,
        fn: Callable[..., R],
        tasks: list[Any],
        common: Any,
        label: str,
        keep: Callable[[int, R], Any] | None,
    ) -> Iterator[Any]:
        from ..progress import progress

        for i, task in progress(list(enumerate(tasks)), len(tasks), label, self.progress):
            out = fn(task) if common is None else fn(common, task)
            yield out if keep is None else keep(i, out)

    def _distributed(
        self,
        fn: Callable[..., R],
        tasks: list[Any],
        common: Any,
        label: str,
        keep: Callable[[int, R], Any] | None,
        batch: int,
    ) -> list[Any]:
        from distributed import as_completed

        from ..progress import progress

        client = self._client
        if not tasks:
            return []
        starts = list(range(0, len(tasks), batch))
        chunks = [tasks[i : i + batch] for i in starts]
        shared = None if common is None else client.scatter(common, broadcast=True, hash=False)
        # Only ``pending`` and ``as_completed`` hold the futures: a result is released on
        # the cluster once it is fetched.
        pending: list[Any] = client.map(_run_batch, chunks, fn=fn, common=shared, pure=False)
        index = {f.key: i for i, f in enumerate(pending)}
        ready = as_completed(pending)
        done = [False] * len(chunks)
        out: list[Any] = []

        def finished() -> Iterator[None]:
            nxt = 0
            for f in ready:
                done[index[f.key]] = True
                while nxt < len(chunks) and done[nxt]:
                    values = pending[nxt].result()
                    pending[nxt] = None  # release it on the cluster
                    for value in values:
                        out.append(value if keep is None else keep(len(out), value))
                        yield None
                    nxt += 1

        try:
            for _ in progress(finished(), len(tasks), label, self.progress):
                pass
        except BaseException:
            client.cancel([f for f in pending if f is not None])
            raise
        return out


def _run_batch(tasks: list[Any], fn: Callable[..., R], common: Any) -> list[R]:
    """What one Dask task runs: ``fn`` on each of a batch of tasks, in order."""
    return [fn(task) if common is None else fn(common, task) for task in tasks]


def run_sweep(
    fn: Callable[..., R],
    tasks: Sequence[Any],
    *,
    workers: int = 1,
    scheduler: str | None = None,
    progress: bool = True,
    common: Any = None,
    label: str = "sweep",
    keep: Callable[[int, R], Any] | None = None,
    batch: int | str = 1,
) -> list[Any]:
    """One sweep on its own engine: :class:`Sweep` (``workers``, ``scheduler``,
    ``progress``) and :meth:`Sweep.run` (``fn``, ``tasks``, ``common``, ``label``,
    ``keep``, ``batch``). Results in task order."""
    with Sweep(workers, scheduler, progress) as sweep:
        return sweep.run(fn, tasks, common=common, label=label, keep=keep, batch=batch)


def _connect(workers: int, scheduler: str | None) -> tuple[Any, Any]:
    """A Dask client (and the local cluster it talks to, or None)."""
    import logging

    try:
        from distributed import Client, LocalCluster
    except ImportError as exc:
        flag = "--scheduler" if scheduler is not None else "--workers > 1"
        raise InputError(f"{flag} needs Dask's distributed scheduler: {INSTALL_HINT}") from exc
    # The scheduler of a local cluster runs in this process: its start-up chatter is not
    # the run's news (warnings and errors still show).
    logging.getLogger("distributed").setLevel(logging.WARNING)
    if scheduler is not None:
        try:
            return Client(scheduler, timeout=CONNECT_TIMEOUT_S), None
        except (OSError, TimeoutError) as exc:
            raise InputError(
                f"--scheduler {scheduler}: no Dask scheduler answered within "
                f"{CONNECT_TIMEOUT_S:g} s ({type(exc).__name__})"
            ) from None
    import dask

    # The statistical profiler samples each worker's stack every 10 ms, taking the GIL
    # from the trial: off, as nobody looks at a dashboard here.
    with dask.config.set({"distributed.worker.profile.enabled": False}):
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",  # any free port: several sweeps may run on one machine
            silence_logs=logging.ERROR,
        )
    try:
        return Client(cluster), cluster
    except BaseException:
        cluster.close()
        raise


def write_trials_csv(path: str | os.PathLike[str], rows: Sequence[Mapping[str, Any]]) -> Path:
    """Write one row per trial to ``path`` (CSV, header from the keys of all rows in first
    seen order), atomically; returns the path. A nested mapping becomes ``key.sub``
    columns, a sequence one space-separated cell; floats keep full precision
    (``repr``), booleans are 0 / 1, ``None`` and NaN are empty cells (missing)."""
    path = Path(path)
    if path.is_dir():
        raise InputError(f"--trials-csv {path} is a directory; give a file name")
    rows = [_flat(row) for row in rows]
    columns: dict[str, None] = {}
    for row in rows:
        columns.update(dict.fromkeys(row))
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_file(path, newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(columns), lineterminator="\n")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _cell(v) for k, v in row.items()})
    return path


def _flat(row: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in row.items():
        if isinstance(value, Mapping):
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def _cell(value: Any) -> Any:
    if value is None:
        return ""
    if isinstance(value, bool | np.bool_):
        return int(value)
    if isinstance(value, float | np.floating):
        return "" if math.isnan(value) else repr(float(value))
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, list | tuple | np.ndarray):
        return " ".join(str(_cell(v)) for v in np.asarray(value).ravel().tolist())
    return value
