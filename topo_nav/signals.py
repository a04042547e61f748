"""SIGINT and SIGTERM held back while something must finish whole: a run log's record
and its closing summary (:mod:`topo_nav.runlog`), a robot's stop and its session's close
(:class:`topo_nav.io.zenoh_robot.ZenohRobot`). A signal that comes meanwhile (a second
Ctrl-C) runs its handler right after, so a file is written whole and no thread a native
library started is left running when the process exits.

In the CLI's own process (:func:`owning_process`) the command's end is marked too
(:func:`command_done`): from then on the two signals are ignored, so the exit code says
how the command ended, never that a late Ctrl-C came.
"""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from .errors import Terminated

_HELD_SIGNALS = (signal.SIGINT, signal.SIGTERM)
#: While a deferral is installed in the main thread (:func:`install_deferral`: a run log
#: is open, a robot is closing), SIGINT and SIGTERM go to :func:`_defer`,
#: which runs the handler they had (``_saved``) at once, or, inside a
#: :func:`signals_held` block (``_depth`` > 0), right after it. A signal mask would not
#: do: the kernel may hand the signal to any thread that does not block it (numpy's
#: BLAS threads, a native library's), and Python then runs the handler in the main
#: thread at its next instruction, inside the write.
_saved: dict[int, Any] = {}
_installed = 0
_depth = 0
_pending: list[int] = []
#: True while the CLI runs the process's own command (:func:`owning_process`): then
#: :func:`command_done` ignores SIGINT and SIGTERM for the rest of the process.
_owned = False


def _forward(signum: int, frame: Any) -> None:
    """Do what ``signum``'s own handler would have done."""
    handler = _saved.get(signum, signal.SIG_DFL)
    if callable(handler):
        handler(signum, frame)
    elif handler == signal.SIG_DFL:
        signal.signal(signum, signal.SIG_DFL)
        os.kill(os.getpid(), signum)


def _defer(signum: int, frame: Any) -> None:
    if _depth:
        _pending.append(signum)
    else:
        _forward(signum, frame)


def install_deferral() -> None:
    """Route SIGINT and SIGTERM through :func:`_defer` (main thread; nests)."""
    global _installed
    if threading.current_thread() is not threading.main_thread():
        return
    if _installed == 0:
        for sig in _HELD_SIGNALS:
            _saved[sig] = signal.signal(sig, _defer)
    _installed += 1


def remove_deferral() -> None:
    """Undo one :func:`install_deferral`; the last one puts the handlers back."""
    global _installed
    if threading.current_thread() is not threading.main_thread() or _installed == 0:
        return
    _installed -= 1
    if _installed == 0:
        for sig in _HELD_SIGNALS:
            if signal.getsignal(sig) is _defer:
                signal.signal(sig, _saved[sig])
        _saved.clear()


@contextmanager
def signals_held() -> Iterator[None]:
    """Hold SIGINT and SIGTERM back in the main thread until the block ends.

    A signal that arrives meanwhile runs its handler right after the block, so a
    record is either written whole or not at all (while a deferral is installed, see
    :func:`_defer`).
    """
    global _depth
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _depth += 1
    try:
        yield
    finally:
        _depth -= 1
        if _depth == 0 and _pending:
            signum = _pending[0]
            _pending.clear()
            _forward(signum, None)


@contextmanager
def signals_deferred() -> Iterator[None]:
    """:func:`signals_held` whether or not a run log has the deferral installed: the
    block runs to its end, and a signal that came meanwhile acts right after it."""
    install_deferral()
    try:
        with signals_held():
            yield
    finally:
        remove_deferral()


def _raise_terminated(signum: int, frame: Any) -> None:
    raise Terminated(signum)


@contextmanager
def terminate_as_interrupt() -> Iterator[None]:
    """Within the block, SIGTERM raises :class:`~topo_nav.errors.Terminated` (like Ctrl-C
    raises ``KeyboardInterrupt``), so ``with`` blocks stop a robot and close run logs
    before the process exits. Both signals are unblocked first: a mask inherited from the
    parent would otherwise hold them back for the whole run. Outside the main thread
    the signals are left alone."""
    try:
        previous = signal.signal(signal.SIGTERM, _raise_terminated)
    except ValueError:  # not the main thread
        yield
        return
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})
    try:
        yield
    finally:
        _restore(signal.SIGTERM, previous)


@contextmanager
def stop_on_signals(stop: Callable[[], None]) -> Iterator[list[int]]:
    """Within the block SIGINT and SIGTERM call ``stop()`` and are noted in the list the
    block gets, instead of raising: work that ends on a signal (a recording, a server)
    ends there and still saves or says what it did; a second signal meanwhile is noted
    too and changes nothing. After the block, :func:`raise_caught` exits as the first
    signal would have. Outside the main thread the signals are left alone.

    ``stop`` runs in the interrupted thread, between two of its instructions: it must
    take no lock that thread may hold (``threading.Event.set`` takes its condition's,
    which the thread's own ``Event.wait`` holds at moments): set a flag, or an Event
    nothing in the main thread waits on."""
    caught: list[int] = []

    def handler(signum: int, frame: object) -> None:
        caught.append(signum)
        stop()

    try:
        old = {s: signal.signal(s, handler) for s in _HELD_SIGNALS}
    except ValueError:  # not the main thread
        yield caught
        return
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, set(_HELD_SIGNALS))
    try:
        yield caught
    finally:
        for s, h in old.items():
            _restore(s, h)


def raise_caught(caught: list[int]) -> None:
    """Raise what the first of ``caught`` signals means (``KeyboardInterrupt`` for SIGINT,
    :class:`~topo_nav.errors.Terminated` for SIGTERM: the CLI exits 130 or 143); nothing
    when none came."""
    if caught:  # a signal meanwhile raises in the unwinding: the same exit
        raise Terminated(caught[0]) if caught[0] == signal.SIGTERM else KeyboardInterrupt


def _restore(signum: int, handler: Any) -> None:
    """Put ``handler`` back on ``signum``, unless the block ignored the signal meanwhile
    (:func:`ignore_signals`, or anyone's ``SIG_IGN``: the process is on its way out and
    stays so)."""
    if signal.getsignal(signum) is not signal.SIG_IGN:
        signal.signal(signum, handler)


@contextmanager
def owning_process(owned: bool = True) -> Iterator[None]:
    """Mark whose the process is within the block.

    Parameters
    ----------
    owned
        True: the command is the process's own (``topo-nav``, ``python -m topo_nav``),
        so :func:`command_done` ignores its signals for good. False (the CLI called from
        code, even from within an owned command): :func:`command_done` leaves the
        caller's handlers as they are.
    """
    global _owned
    before = _owned
    _owned = owned
    try:
        yield
    finally:
        _owned = before


def command_done() -> None:
    """The command has ended: its work done (its file in place) or its error said. In
    the CLI's own process (:func:`owning_process`), SIGINT and SIGTERM are ignored from
    now on, so that one on the way out (a Ctrl-C just after the rename, a second one)
    neither turns the ended command into 130 or 143 nor kills the process. Called from
    code, the caller's handlers stay."""
    if _owned:
        ignore_signals()


def forget_caught_interrupts() -> None:
    """Clear CPython's note that a ``KeyboardInterrupt`` went unhandled, which one that
    was handled may have left behind.

    CPython (3.11 at least) notes it whenever a ``KeyboardInterrupt`` ends code it runs
    from a string (``exec``, ``eval``: dataclasses, attrs and ``namedtuple`` build their
    methods so), even when a caller catches it later; after ``python -m`` (not after a
    console script, which leaves by ``sys.exit``'s own path) it then ends the process by
    SIGINT, status -2, whatever code was returned. Running a string clears the note, so
    an empty one does; a CPython that keeps no such note is left as it was.
    """
    exec("")


def ignore_signals() -> None:
    """Ignore SIGINT and SIGTERM from now on (main thread): for a process already on its
    way out after one (the CLI's), so that a second Ctrl-C cannot cut its last words
    short."""
    if threading.current_thread() is threading.main_thread():
        for sig in _HELD_SIGNALS:
            signal.signal(sig, signal.SIG_IGN)
