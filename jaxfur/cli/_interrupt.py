"""Ctrl-C (and SIGTERM) for the command line: deferred to a safe point, then one line and
exit code 130 (143 for SIGTERM), no traceback, no partial output.

Why not Python's default ``KeyboardInterrupt``: jaxlib compiles on a thread of the
backend's thread pool and the main thread waits for it in
``jax::BlockUntilReadyWithCancel``, which polls ``PyErr_CheckSignals``. Under the default
SIGINT handler that poll raises ``KeyboardInterrupt`` and the wait is abandoned, but the
compile goes on. The exception reaches the top, the interpreter finalises, the garbage
collector frees the ``PyClient`` (``~PjRtClient`` destroys its devices, then joins its
thread pool), and the still-running compile calls ``SingleDeviceSharding::Create`` on a
destroyed device: SIGSEGV, a few seconds after the traceback. Catching the
``KeyboardInterrupt`` and returning 130 does not help (the same finalisation follows).

The policy here, for the first signal (SIGINT or SIGTERM):

- the main thread is inside JAX (a frame of the ``jax`` package on its stack: tracing,
  lowering, waiting for a compile, dispatching), or a thread compiling for it is (named
  ``jaxfur-compile...``: a fit's programs compiled ahead, ``fitting._kept``): no output of
  ours is half-written, so the process ends at once;
- elsewhere the handler only records it and prints one line; the command raises
  ``Interrupted`` at its next ``check_interrupt()`` (between solver steps, between frames,
  before writing outputs), unless the main thread enters JAX first (a watcher thread
  looks every 50 ms), which ends the process at once as above;
- inside ``writing_outputs()`` (and while JAX writes its persistent compilation cache)
  it waits, so a command's outputs are written all or not at all.

A second signal ends the process at once, anywhere. "At once" is: remove the paths
registered with ``remove_on_interrupt`` (a folder this run created, temporary files),
flush stdio, print one line and ``os._exit(128 + signum)``, which skips interpreter
finalisation: the one safe way out while XLA may still be compiling on its pool thread.
The handler never raises, so no ``KeyboardInterrupt`` is lost in a garbage-collector
callback either (jax's ``_xla_gc_callback`` swallowed one: the fit ran to the end).

Use::

    exit_process(run_cli(main, argv))  # the console entry point (sys.exit would do)

    for step in ...:               # at every safe point, in library or command code
        check_interrupt()

    with writing_outputs():        # a command's output phase (check_interrupt on entry)
        ...

Outside ``deferred_interrupt`` (library use), ``check_interrupt`` does nothing and Python's
own handlers apply. This module imports neither JAX nor the rest of jaxfur.
"""

from __future__ import annotations

import atexit
import os
import shutil
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import NoReturn

__all__ = [
    "Interrupted",
    "check_interrupt",
    "deferred_interrupt",
    "exit_process",
    "interrupt_pending",
    "line_open",
    "remove_on_interrupt",
    "run_cli",
    "writing_outputs",
]

_NAMES = {signal.SIGINT: "Ctrl-C", signal.SIGTERM: "SIGTERM"}


class Interrupted(KeyboardInterrupt):
    """Raised by ``check_interrupt`` at a safe point after a deferred signal.

    A ``KeyboardInterrupt``, so ``except Exception`` does not swallow it and the cleanup
    of ``except BaseException`` / ``finally`` blocks (``write_atomic``) runs.

    Arguments
    ---------
    signum : int
        The signal received (``signal.SIGINT`` or ``signal.SIGTERM``).
    """

    def __init__(self, signum: int = signal.SIGINT):
        super().__init__(f"interrupted by {_NAMES.get(signum, f'signal {signum}')}")
        self.signum = signum

    @property
    def exit_code(self) -> int:
        """The shell's code for death by this signal: ``128 + signum`` (130, 143)."""
        return 128 + self.signum


class _State:
    """What the handler records; only the main thread writes it."""

    def __init__(self) -> None:
        self.depth = 0  # nesting of active deferred_interrupt blocks
        self.prog = "jaxfur"
        self.signum: int | None = None  # the first signal received, until handled
        self.count = 0  # signals received in this block
        self.raised = False  # check_interrupt has raised for the current signal
        self.paths: list[str] = []  # created by this run: removed if it is interrupted
        self.quick = True  # a signal while the main thread is inside JAX exits at once
        self.writing = 0  # nesting of writing_outputs blocks: no quick exit
        self.kept = False  # a writing_outputs block has finished: the outputs stay
        self.wake = threading.Event()  # set by the handler (a signal) and at the block's end
        self.done = True  # the block has ended: the watcher stops
        self.line_open = False  # a progress bar is drawn in place on stderr (no newline yet)


_state = _State()


def _say(text: str) -> None:
    """One line on stderr with ``os.write``: safe inside a handler that may have
    interrupted a ``print`` to the same stream (a buffered write is not reentrant). It
    starts on a line of its own when a progress bar is open (``line_open``)."""
    if _state.line_open and not text.startswith("\n"):
        text = "\n" + text
    _state.line_open = False
    try:
        os.write(2, (text + "\n").encode(errors="replace"))
    except OSError:
        pass


def _remove_paths() -> None:
    for path in reversed(_state.paths):  # the newest first: files before their folders
        try:
            if os.path.isdir(path) and not os.path.islink(path):
                shutil.rmtree(path, ignore_errors=True)
            elif os.path.lexists(path):
                os.unlink(path)
        except OSError:
            pass
    _state.paths.clear()


def _quit_now(signum: int, message: str) -> None:
    """End the process at once: remove this run's registered outputs, flush stdio, and
    ``os._exit`` without interpreter finalisation, which would crash while XLA still
    compiles on a pool thread (see the module doc)."""
    _remove_paths()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except Exception:  # noqa: BLE001 - a stream may be closed or mid-write
            pass
    _say(f"{_state.prog}: {message}")
    os._exit(128 + signum)


_CACHE_WRITERS = ("compilation_cache.py", "lru_cache.py")  # jax's persistent cache


def _in_jax(frame) -> bool:
    """Whether the main thread is inside JAX: a frame of the ``jax`` package on the stack
    (tracing our functions, lowering, compiling, dispatching), not in the code writing
    JAX's persistent compilation cache. While it waits for a compile, the handler runs
    inside ``PyErr_CheckSignals`` and ``frame`` is jax's ``backend_compile_and_load``."""
    jax = sys.modules.get("jax")
    root = os.path.dirname(getattr(jax, "__file__", None) or "") if jax is not None else ""
    if not root:
        return False
    root = os.path.join(root, "")
    inside = False
    while frame is not None:
        name = frame.f_code.co_filename
        if name.startswith(root):
            if name.endswith(_CACHE_WRITERS):
                return False
            inside = True
        frame = frame.f_back
    return inside


_COMPILING = "jaxfur-compile"  # threads compiling for the main one (fitting._kept.COMPILING)


def _compiling_stacks() -> list:
    """The stacks of the threads compiling for the main one (``_COMPILING``)."""
    frames = sys._current_frames()
    names = [t for t in threading.enumerate() if t.name.startswith(_COMPILING)]
    return [frames[t.ident] for t in names if t.ident in frames]


def _writing_jax_cache(frame) -> bool:
    """A frame of JAX's persistent-cache writer (``_CACHE_WRITERS`` of the ``jax``
    package) on the stack."""
    while frame is not None:
        name = frame.f_code.co_filename
        if name.endswith(_CACHE_WRITERS) and f"{os.sep}jax{os.sep}" in name:
            return True
        frame = frame.f_back
    return False


def _in_jax_anywhere(frame) -> bool:
    """``_in_jax`` of the main thread's ``frame`` or of a thread compiling for it, while no
    such thread writes JAX's persistent cache (a cut entry would be a corrupt one)."""
    stacks = [frame, *_compiling_stacks()]
    return any(_in_jax(f) for f in stacks) and not any(_writing_jax_cache(f) for f in stacks)


def _quit_if_in_jax(signum: int, frame) -> None:
    if _state.quick and not _state.writing and _in_jax_anywhere(frame):
        if _state.kept:
            _quit_now(signum, "interrupted after the output was written (kept)")
        _quit_now(signum, "interrupted; no output written")


def _handler(signum: int, frame) -> None:
    _state.count += 1
    if _state.count > 1:
        _quit_now(signum, "interrupted again; stopped at once")
    _quit_if_in_jax(signum, frame)
    _state.signum, _state.raised = signum, False
    again = "Ctrl-C" if signum == signal.SIGINT else "the signal"
    # the leading newline ends a progress bar drawn in place with "\r"
    _say(f"\n{_state.prog}: interrupted; stopping at the next safe point ({again} again: now)")
    _state.wake.set()


def _watch(main_id: int) -> None:
    """While a signal is pending (not yet raised), look at the main thread's stack every
    50 ms: once it is inside JAX (outside ``writing_outputs``), end the process, rather
    than wait for a safe point that may come only after a compile."""
    while not _state.done:
        _state.wake.wait()
        _state.wake.clear()  # the handler sets signum before wake: nothing is missed
        signum = _state.signum
        while not _state.done and signum is not None and not _state.raised:
            _quit_if_in_jax(signum, sys._current_frames().get(main_id))
            time.sleep(0.05)
            signum = _state.signum


@contextmanager
def deferred_interrupt(
    prog: str = "jaxfur",
    signals: Sequence[int] = (signal.SIGINT, signal.SIGTERM),
    quick_exit_in_jax: bool = True,
) -> Iterator[None]:
    """Defer ``signals`` to the next ``check_interrupt()`` while the block runs.

    The handler records the signal and prints one line. A second signal, or (with
    ``quick_exit_in_jax``, outside ``writing_outputs``) a first one that finds the main
    thread inside JAX (tracing, lowering, compiling), removes the paths given to
    ``remove_on_interrupt`` and exits at once with ``128 + signum``. A signal still pending
    when the block ends is raised there as ``Interrupted`` (the end of the block is a safe
    point), unless an exception is already leaving it. Nested blocks share the outer one's
    handlers. Outside the main thread, and for a signal the process was told to ignore
    (``SIG_IGN``, e.g. a background job), nothing changes.

    Arguments
    ---------
    prog : str
        The name the one-line messages start with (``jaxfur fit``).
    signals : sequence of int
        The signals to defer (default SIGINT and SIGTERM).
    quick_exit_in_jax : bool
        Exit at once on a signal while the main thread is inside JAX instead of waiting
        for the next safe point (which may come only after a long compile).

    Returns
    -------
    A context manager; ``Interrupted`` may leave it.
    """
    if threading.current_thread() is not threading.main_thread():
        yield  # signal handlers are the main thread's
        return
    if _state.depth:
        _state.depth += 1
        try:
            yield
        finally:
            _state.depth -= 1
        return
    previous = {}
    for s in signals:
        old = signal.getsignal(s)
        if old is not signal.SIG_IGN:
            previous[s] = old
            signal.signal(s, _handler)
    _state.depth, _state.prog, _state.quick, _state.writing = 1, prog, quick_exit_in_jax, 0
    _state.signum, _state.count, _state.raised, _state.kept = None, 0, False, False
    _state.paths.clear()
    _state.done = False
    _state.wake.clear()
    watcher = None
    if quick_exit_in_jax and previous:
        watcher = threading.Thread(
            target=_watch, args=(threading.get_ident(),), name="jaxfur-interrupt", daemon=True
        )
        watcher.start()
    try:
        yield
        check_interrupt()
    finally:
        _state.depth, _state.done = 0, True
        _state.wake.set()
        if watcher is not None:
            watcher.join()
        for s, old in previous.items():
            signal.signal(s, old if old is not None else signal.SIG_DFL)


def check_interrupt() -> None:
    """A safe point: raise ``Interrupted`` if a deferred signal is pending.

    Costs one attribute read; call it between solver steps, between frames, after a
    compile returns and before a command writes its outputs. Raises once per signal (an
    ``except KeyboardInterrupt`` that goes on is not interrupted again by the same one),
    and not inside ``writing_outputs``.

    Returns
    -------
    None; raises ``Interrupted`` (a ``KeyboardInterrupt``).
    """
    signum = _state.signum
    if signum is not None and not _state.raised and not _state.writing:
        _state.raised = True
        raise Interrupted(signum)


@contextmanager
def writing_outputs() -> Iterator[None]:
    """A command's output phase: ``check_interrupt()`` on entry (the last safe point), then
    no quick exit, so a first signal waits for the next ``check_interrupt`` after the block
    and the outputs are written all or not at all; once the block is done, the paths given
    to ``remove_on_interrupt`` are kept (``run_cli`` reports them kept, exit code 130).

    Returns
    -------
    A context manager.
    """
    check_interrupt()
    _state.writing += 1
    try:
        yield
    finally:
        _state.writing -= 1
    if not _state.writing:
        _state.paths.clear()  # complete: an interrupt from here on keeps them
        _state.kept = True


def line_open(is_open: bool) -> None:
    """Tell the messages whether stderr's last line is unfinished (a progress bar redrawn in
    place with ``"\\r"``): then they start on a new line.

    Arguments
    ---------
    is_open : bool
        True after drawing a bar without its newline, False after the newline.
    """
    _state.line_open = is_open


def interrupt_pending() -> int | None:
    """The deferred signal not yet handled (``signal.SIGINT`` ...), or ``None``.

    Returns
    -------
    int or None
    """
    return _state.signum


def remove_on_interrupt(path) -> str:
    """Register ``path`` (a file or folder this run created) to be removed if the run ends
    by an interrupt, so that no partial output is left; forgotten when ``run_cli``'s
    command returns normally. A folder that existed before the run must not be given.

    Arguments
    ---------
    path : str or os.PathLike
        The path; it need not exist yet.

    Returns
    -------
    str
        ``path`` as a string (so ``os.makedirs(remove_on_interrupt(out))`` reads well).
    """
    path = os.fspath(path)
    if _state.depth:
        _state.paths.append(os.path.abspath(path))
    return path


def _late_handler(signum: int, frame) -> None:
    """A signal while the interpreter exits (jax's ``atexit`` clean-up takes a moment): the
    command is over, so end at once rather than print a ``KeyboardInterrupt`` traceback."""
    _quit_now(signum, "interrupted while exiting")


def _arm_late_handler() -> None:
    for s in (signal.SIGINT, signal.SIGTERM):
        if signal.getsignal(s) is not signal.SIG_IGN:
            signal.signal(s, _late_handler)


def _guard_the_exit() -> None:
    """Run ``_arm_late_handler`` first at interpreter exit: ``atexit`` runs the newest
    registration first, so re-register it after the command (which imported jax, whose
    ``clean_up`` was registered then)."""
    atexit.unregister(_arm_late_handler)
    atexit.register(_arm_late_handler)


def _may_exit_early() -> bool:
    """Whether ``exit_process`` may skip the interpreter's teardown: no profiler or tracer
    (cProfile, a debugger, coverage write their results at the normal exit), no other
    non-daemon thread (the normal exit would wait for it), the main thread."""
    if sys.getprofile() is not None or sys.gettrace() is not None:
        return False
    if threading.current_thread() is not threading.main_thread():
        return False
    return not any(
        t is not threading.main_thread() and not t.daemon and t.is_alive()
        for t in threading.enumerate()
    )


def exit_process(code: int) -> NoReturn:
    """End the process with ``code`` once the command is over (the console entry point's
    last call): the ``atexit`` callbacks run (jax's clean-up among them, with the late
    handler armed first: ``_guard_the_exit``), the standard streams are flushed, then
    ``os._exit(code)``. That skips the interpreter's teardown of its modules: ~0.2 s after
    a fit here, and a window in which a signal finds the default handler again (Python
    resets its handlers as it finalises), so a Ctrl-C there killed the finished command
    with SIGINT instead of ending it with 130. Where that is not safe (``_may_exit_early``),
    or a stream cannot be flushed, it is ``sys.exit(code)``, the normal exit.

    Arguments
    ---------
    code : int
        The exit code (``run_cli``'s).
    """
    if not _may_exit_early():
        sys.exit(code)
    try:
        for stream in (sys.stdout, sys.stderr):
            stream.flush()
    except (OSError, ValueError):  # a closed pipe: Python's own exit reports it
        sys.exit(code)
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # the command's result stands; nothing more to say
            pass
    os._exit(code)


def run_cli(
    main_fn: Callable[[list[str] | None], int],
    argv: list[str] | None = None,
    prog: str = "jaxfur",
    quick_exit_in_jax: bool = True,
) -> int:
    """Run ``main_fn(argv)`` with interrupts deferred; the console entry point's body.

    An interrupt ends it with one line on stderr and exit code 130 (SIGINT) or 143
    (SIGTERM), no traceback, the paths registered with ``remove_on_interrupt`` removed. A
    signal that came after the command's last safe point (while it wrote its outputs,
    which are then complete) still gives 130, with a line saying the output was kept.
    A ``KeyboardInterrupt`` raised another way (``_thread.interrupt_main``) ends the same.
    A signal during the interpreter's exit after it (``atexit`` callbacks) ends the
    process at once with ``128 + signum`` instead of a traceback. The messages start with
    ``prog`` and the first argument if it is not an option (``jaxfur fit``).

    Arguments
    ---------
    main_fn : callable
        The command: ``main_fn(argv) -> exit code``.
    argv : list of str, optional
        The arguments (default: ``sys.argv[1:]``, as ``main_fn`` reads them).
    prog : str
        The name the messages start with.
    quick_exit_in_jax : bool
        As in ``deferred_interrupt``.

    Returns
    -------
    int
        The exit code for ``sys.exit``.
    """
    first = (sys.argv[1:] if argv is None else argv)[:1]
    if first and not first[0].startswith("-"):
        prog = f"{prog} {first[0]}"
    try:
        return _run_deferred(main_fn, argv, prog, quick_exit_in_jax)
    finally:
        if threading.current_thread() is threading.main_thread():
            _guard_the_exit()


def _run_deferred(main_fn, argv, prog: str, quick_exit_in_jax: bool) -> int:
    try:
        with deferred_interrupt(prog, quick_exit_in_jax=quick_exit_in_jax):
            try:
                code = main_fn(argv)
            except KeyboardInterrupt:
                _remove_paths()
                raise
            if _state.signum is not None and _state.raised:
                _remove_paths()  # main_fn caught the Interrupted and reported it itself
                return code
            _state.paths.clear()  # the command is done: its outputs stay
            if _state.signum is not None:  # came after the command's last safe point
                signum, _state.signum = _state.signum, None  # the block's end: no raise
                _say(f"{prog}: interrupted after the output was written (kept)")
                return 128 + signum
            return code
    except KeyboardInterrupt as e:
        if _state.kept:
            _say(f"{prog}: interrupted after the output was written (kept)")
        else:
            _say(f"{prog}: interrupted; no output written")
        return getattr(e, "exit_code", 130)
