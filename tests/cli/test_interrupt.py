"""Ctrl-C and SIGTERM: deferred to a safe point, one line, exit code 130 / 143, no traceback,
no partial output, and no crash when the signal comes during an XLA compile."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

from jaxfur.cli._interrupt import (
    Interrupted,
    _in_jax,
    check_interrupt,
    deferred_interrupt,
    interrupt_pending,
    remove_on_interrupt,
    run_cli,
    writing_outputs,
)

ROOT = Path(__file__).resolve().parents[2]


def _lines(text: str) -> list[str]:
    return [line for line in text.splitlines() if line.strip()]


def test_handler_records_and_check_raises(capfd):
    with deferred_interrupt("jaxfur fit"):
        assert interrupt_pending() is None
        check_interrupt()  # nothing pending: a no-op
        signal.raise_signal(signal.SIGINT)  # the handler runs here and returns
        assert interrupt_pending() == signal.SIGINT
        with pytest.raises(Interrupted) as e:
            check_interrupt()
        assert e.value.signum == signal.SIGINT and e.value.exit_code == 130
        assert isinstance(e.value, KeyboardInterrupt)
        check_interrupt()  # raised once per signal
    err = _lines(capfd.readouterr().err)
    assert err == ["jaxfur fit: interrupted; stopping at the next safe point (Ctrl-C again: now)"]


def test_handlers_restored_and_ignored_signals_left_alone():
    before = signal.getsignal(signal.SIGINT)
    old_term = signal.signal(signal.SIGTERM, signal.SIG_IGN)
    try:
        with deferred_interrupt():
            assert signal.getsignal(signal.SIGINT) is not before
            assert signal.getsignal(signal.SIGTERM) is signal.SIG_IGN  # e.g. nohup
        assert signal.getsignal(signal.SIGINT) is before
    finally:
        signal.signal(signal.SIGTERM, old_term)


def test_check_outside_a_block_does_nothing():
    check_interrupt()
    assert interrupt_pending() is None


def test_pending_signal_raised_when_the_block_ends(capfd):
    with pytest.raises(Interrupted) as e:
        with deferred_interrupt():
            signal.raise_signal(signal.SIGTERM)
            assert interrupt_pending() == signal.SIGTERM
    assert e.value.exit_code == 143
    assert "SIGTERM" in str(e.value)
    capfd.readouterr()


def test_in_jax_recognises_tracing_and_compiling_not_the_cache_writer():
    jax = pytest.importorskip("jax")
    src = os.path.join(os.path.dirname(jax.__file__), "_src")

    def frame_from(filename: str, caller=None):
        """A frame of a function defined in ``filename``, called by ``caller``'s frame."""
        ns: dict = {"sys": sys, "caller": caller}
        code = "def f(inner=None):\n    return inner() if inner else sys._getframe()\n"
        exec(compile(code, filename, "exec"), ns)
        return ns["f"]

    compiler = frame_from(os.path.join(src, "compiler.py"))
    assert _in_jax(compiler())  # waiting for a compile
    ours = frame_from(os.path.join(ROOT, "jaxfur", "model", "shade.py"))
    tracing = frame_from(os.path.join(src, "interpreters", "partial_eval.py"))
    assert _in_jax(tracing(ours))  # our function, traced by jax
    cache = frame_from(os.path.join(src, "lru_cache.py"))
    assert not _in_jax(tracing(cache))  # jax writing its persistent cache
    assert not _in_jax(sys._getframe())
    assert not _in_jax(None)


def test_run_cli_exit_code_one_line_no_traceback(capfd, tmp_path):
    out = tmp_path / "out"

    def main(argv):
        os.makedirs(remove_on_interrupt(out))  # created by this run
        (out / "report.json").write_text("{}")
        signal.raise_signal(signal.SIGINT)
        for _ in range(3):
            check_interrupt()  # the safe point between solver steps
        raise AssertionError("not reached")

    assert run_cli(main, ["fit", "--out", str(out)]) == 130
    err = _lines(capfd.readouterr().err)
    assert err[-1] == "jaxfur fit: interrupted; no output written"
    assert len(err) == 2 and "Traceback" not in "".join(err)
    assert not out.exists()  # no partial output


def test_remove_on_interrupt_files_and_outside_a_block(capfd, tmp_path):
    tmp = tmp_path / "image.tmp.png"
    assert remove_on_interrupt(tmp) == str(tmp)  # outside a block: registers nothing
    old = tmp_path / "old.json"
    old.write_text("{}")

    def main(argv):
        tmp.write_bytes(b"half")
        remove_on_interrupt(tmp)  # a temporary file this run made
        signal.raise_signal(signal.SIGINT)
        check_interrupt()

    assert run_cli(main, ["render"]) == 130
    assert not tmp.exists() and old.exists()  # what was there before stays
    capfd.readouterr()


def test_run_cli_signal_while_writing_keeps_complete_outputs(capfd, tmp_path):
    out = tmp_path / "out"

    def main(argv):
        os.makedirs(remove_on_interrupt(out))
        with writing_outputs():
            (out / "report.json").write_text("{}")
            signal.raise_signal(signal.SIGINT)  # deferred to the end of the block
            check_interrupt()  # a safe point elsewhere (a progress callback): not here
            (out / "params.json").write_text("{}")
        check_interrupt()  # the outputs are complete: kept
        raise AssertionError("not reached")

    assert run_cli(main, ["fit"]) == 130
    assert (out / "report.json").exists() and (out / "params.json").exists()
    assert _lines(capfd.readouterr().err)[-1] == (
        "jaxfur fit: interrupted after the output was written (kept)"
    )


def test_writing_outputs_checks_on_entry(capfd, tmp_path):
    def main(argv):
        signal.raise_signal(signal.SIGINT)
        with writing_outputs():
            raise AssertionError("not reached")

    assert run_cli(main, ["render"]) == 130
    assert _lines(capfd.readouterr().err)[-1] == "jaxfur render: interrupted; no output written"


def test_run_cli_signal_after_the_last_safe_point(capfd):
    def main(argv):
        signal.raise_signal(signal.SIGINT)
        return 0  # no check_interrupt after it: the command finished

    assert run_cli(main, ["calibrate"]) == 130
    assert _lines(capfd.readouterr().err)[-1] == (
        "jaxfur calibrate: interrupted after the output was written (kept)"
    )


def test_run_cli_sigterm_and_plain_keyboard_interrupt(capfd):
    def term(argv):
        signal.raise_signal(signal.SIGTERM)
        check_interrupt()

    def plain(argv):
        raise KeyboardInterrupt  # e.g. _thread.interrupt_main

    assert run_cli(term, ["fit-batch"]) == 143
    assert run_cli(plain, []) == 130
    err = _lines(capfd.readouterr().err)
    assert err[-1] == "jaxfur: interrupted; no output written"
    assert "Traceback" not in "".join(err)


def test_run_cli_passes_through(capfd):
    assert run_cli(lambda argv: 0, ["render"]) == 0
    assert run_cli(lambda argv: 2, ["render"]) == 2
    assert capfd.readouterr().err == ""


def test_run_cli_when_main_reports_the_interrupt_itself(capfd, tmp_path):
    out = tmp_path / "out"

    def main(argv):
        os.makedirs(remove_on_interrupt(out))
        try:
            signal.raise_signal(signal.SIGINT)
            check_interrupt()
        except KeyboardInterrupt:
            print("jaxfur fit: interrupted; no output written", file=sys.stderr)
            return 130

    assert run_cli(main, ["fit"]) == 130
    assert not out.exists()
    assert len(_lines(capfd.readouterr().err)) == 2  # no second final line


def test_not_the_main_thread_changes_nothing():
    seen = []

    def worker():
        with deferred_interrupt():
            seen.append(signal.getsignal(signal.SIGINT))
            check_interrupt()

    before = signal.getsignal(signal.SIGINT)
    t = threading.Thread(target=worker)
    t.start()
    t.join()
    assert seen == [before]


_EXITING = textwrap.dedent(
    """
    import atexit, sys, time
    from jaxfur.cli._interrupt import run_cli

    def slow_clean_up():  # registered before run_cli, as jax's clean_up: runs after its guard
        print("exiting", file=sys.stderr, flush=True)
        for _ in range(200):
            time.sleep(0.05)

    atexit.register(slow_clean_up)
    sys.exit(run_cli(lambda argv: 0, ["run"], prog="child"))
    """
)


def test_signal_during_interpreter_exit_no_traceback():
    p = subprocess.Popen(
        [sys.executable, "-c", _EXITING],
        stderr=subprocess.PIPE,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
        text=True,
    )
    assert "exiting" in p.stderr.readline()
    p.send_signal(signal.SIGINT)
    err = p.stderr.read()
    assert p.wait(60) == 130
    assert "Traceback" not in err
    assert _lines(err) == ["child run: interrupted while exiting"]


# exit_process: atexit callbacks run, buffered output is flushed (a pipe, 1 MB), the code
# is the command's; with a tracer or a non-daemon thread it is the normal exit.
_EXIT = textwrap.dedent(
    """
    import atexit, os, sys, threading, time
    from jaxfur.cli._interrupt import exit_process

    class Teardown:  # the interpreter's teardown of __main__ would print this
        def __del__(self):
            print("teardown")

    keep = Teardown()
    atexit.register(lambda: print("atexit ran"))
    if os.environ.get("MODE") == "tracer":
        sys.settrace(lambda *a: None)
    if os.environ.get("MODE") == "thread":
        threading.Thread(target=lambda: (time.sleep(0.3), print("thread done"))).start()
    sys.stdout.write("x" * 1_000_000)
    print("|err", file=sys.stderr)
    exit_process(3)
    print("never")
    """
)


@pytest.mark.parametrize("mode", ["fast", "tracer", "thread"])
def test_exit_process_runs_atexit_flushes_and_keeps_the_code(mode):
    r = subprocess.run(
        [sys.executable, "-c", _EXIT],
        capture_output=True,
        env=dict(os.environ, PYTHONPATH=str(ROOT), MODE=mode),
        text=True,
        timeout=60,
    )
    assert r.returncode == 3, r.stderr
    lines = r.stdout.split("\n")
    assert lines[0] == "x" * 1_000_000 + ("thread done" if mode == "thread" else "atexit ran")
    assert "never" not in r.stdout and r.stderr == "|err\n"
    if mode == "thread":  # the normal exit waited for it, then ran atexit
        assert lines[1] == "atexit ran"
    # the fast path ends before the teardown; the normal exit tears __main__ down (not
    # seen under a tracer: _may_exit_early below)
    if mode != "tracer":
        assert ("teardown" in lines) == (mode == "thread"), r.stdout[-200:]


def test_no_early_exit_under_a_profiler_or_a_tracer():
    from jaxfur.cli._interrupt import _may_exit_early

    trace, profile = sys.gettrace(), sys.getprofile()
    assert _may_exit_early() == (trace is None and profile is None)
    try:
        sys.setprofile(lambda *a: None)
        assert not _may_exit_early()
        sys.setprofile(profile)
        sys.settrace(lambda *a: None)
        assert not _may_exit_early()
    finally:
        sys.settrace(trace)
        sys.setprofile(profile)


# A small command: the handler is installed before JAX is imported (as the console entry
# point does), a moderately large function is compiled, then "solver steps" run.
_CHILD = textwrap.dedent(
    """
    import os, sys, time
    from jaxfur.cli._interrupt import check_interrupt, remove_on_interrupt, run_cli

    def main(argv):
        import jax
        import jax.numpy as jnp

        n, tmp = int(argv[1]), argv[2]
        open(remove_on_interrupt(tmp), "w").close()  # a partial output

        def f(x, w):
            for i in range(n):  # every layer uses the last once: compile time ~ n
                x = jnp.roll(jnp.tanh(w @ x * (1.0 + 1e-3 * i) + i % 5), i % 7)
            return x.sum()

        x, w = jnp.ones(64), jnp.eye(64) * 0.5
        print("python", file=sys.stderr, flush=True)
        time.sleep(float(os.environ.get("SLEEP", "0")))  # work outside JAX: no safe point
        lowered = jax.jit(f).lower(x, w)
        print("compiling", file=sys.stderr, flush=True)
        compiled = lowered.compile()
        print("compiled", file=sys.stderr, flush=True)
        check_interrupt()
        for _ in range(600):  # "solver steps", with or without safe points between them
            compiled(x, w).block_until_ready()
            time.sleep(0.1)
            if os.environ.get("CHECK", "1") == "1":
                check_interrupt()
        return 0

    quick = os.environ.get("QUICK", "1") == "1"
    sys.exit(run_cli(main, sys.argv[1:], prog="child", quick_exit_in_jax=quick))
    """
)


def _run_child(
    tmp_path,
    *,
    quick: bool,
    check: bool = True,
    signals=(signal.SIGINT,),
    gap: float = 0.5,
    layers: int = 40,
    mark: str = "compiling",
    sleep: float = 0,
):
    """Start the child, send ``signals`` (``gap`` s apart) from 0.3 s after it says
    ``mark``; returns (exit code, stderr, the temporary file)."""
    tmp = tmp_path / "partial.tmp"
    env = dict(os.environ, QUICK=str(int(quick)), CHECK=str(int(check)), SLEEP=str(sleep))
    env["PYTHONPATH"] = str(ROOT)
    env.pop("XLA_FLAGS", None)
    p = subprocess.Popen(
        [sys.executable, "-c", _CHILD, "run", str(layers), str(tmp)],
        stderr=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        env=env,
        text=True,
    )
    err = []
    line = p.stderr.readline()
    while line and mark not in line:
        err.append(line)
        line = p.stderr.readline()
    err.append(line)
    time.sleep(0.3)
    for i, s in enumerate(signals):
        if i:
            time.sleep(gap)
        if p.poll() is None:
            p.send_signal(s)
    _, rest = p.communicate(timeout=600)
    return p.returncode, "".join(err) + rest, tmp


@pytest.mark.extensive
@pytest.mark.parametrize("quick", [True, False], ids=["quick-exit", "deferred"])
def test_sigint_during_compile_exits_130_without_crash(tmp_path, quick):
    rc, err, tmp = _run_child(tmp_path, quick=quick)
    assert rc == 130, err  # not -11 / 139 (SIGSEGV), not -2 (an uncaught KeyboardInterrupt)
    assert "Traceback" not in err and "Fatal Python error" not in err, err
    assert _lines(err)[-1] == "child run: interrupted; no output written", err
    assert not tmp.exists()
    if not quick:
        assert "compiled" in err  # the compile was left to finish


@pytest.mark.extensive
def test_pending_sigint_quits_when_jax_starts(tmp_path):
    # the signal comes during Python work (no safe point, not inside JAX): it is deferred,
    # and the process ends as soon as the main thread enters JAX (lowering, compiling)
    rc, err, tmp = _run_child(tmp_path, quick=True, mark="python", sleep=2.0)
    assert rc == 130, err
    assert "Traceback" not in err and "Fatal Python error" not in err, err
    assert "stopping at the next safe point" in err and "compiled" not in err, err
    assert _lines(err)[-1] == "child run: interrupted; no output written", err
    assert not tmp.exists()


@pytest.mark.extensive
def test_second_sigint_quits_at_once_and_sigterm_gives_143(tmp_path):
    # no quick exit and no safe point: only the second signal can stop it
    signals = (signal.SIGINT, signal.SIGINT)
    rc, err, tmp = _run_child(tmp_path, quick=False, check=False, signals=signals)
    assert rc == 130, err
    assert "Traceback" not in err and "Fatal Python error" not in err, err
    assert _lines(err)[-1] == "child run: interrupted again; stopped at once", err
    assert not tmp.exists()
    rc, err, tmp = _run_child(tmp_path, quick=True, signals=(signal.SIGTERM,))
    assert rc == 143, err
    assert "Traceback" not in err and "Fatal Python error" not in err, err
    assert not tmp.exists()
