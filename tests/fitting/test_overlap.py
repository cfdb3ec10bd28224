"""The fit's programs compiled ahead (``_kept.compile_ahead``, under ``keeping_programs``):
the pass and the linear solve are made on a thread from ``prepare``'s output types while
``prepare`` compiles and runs. What is made there is the program the caller would have made
(the same key and the same lowered text as on the real arrays), a fit ends where a fit
compiled in order ends, to the bit, a failure there raises where the program is needed,
and a Ctrl-C while it compiles ends the command at once."""

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxfur
from jaxfur.cli import _interrupt
from jaxfur.fitting import _kept, _program
from jaxfur.fitting._fit import compile_fit, fit
from jaxfur.fitting._kept import arg_types, keeping_programs, out_avals, program_key
from jaxfur.fitting._problem import FitProblem
from jaxfur.render import placeholder_gbuffer

ROOT = Path(__file__).resolve().parents[2]
FREE = ("wet.Kd", "dry.p", "albedo")  # the albedo factors: a linear solve too


def _problem(tiger, **kw):
    sc, gb, truth, tg = tiger
    start = jaxfur.preset("dalmatian")
    return FitProblem.make(gb, sc.lights, tg, [0.0, 1.0], start, free=FREE, **kw)


def test_out_avals_keep_weak_types():
    """``out_avals`` of a lowered and of a compiled program are the types of what it
    returns, weak types included (``out_info`` drops them: a key from it would differ)."""

    def f(x):
        return {"x": x * 2, "w": 3.0, "n": jnp.sum(x > 0), "k": jnp.asarray(4)}

    x = jnp.ones(3, jnp.float32)
    lowered = jax.jit(f).lower(x)
    out = lowered.compile()(x)
    assert any(v.weak_type for v in out.values())
    assert arg_types(out_avals(lowered)) == arg_types(out)
    assert arg_types(out_avals(lowered.compile())) == arg_types(out)
    assert arg_types(lowered.out_info) != arg_types(out)


# default tier: the fit below fails if the pass made ahead is not the one used (l2)
@pytest.mark.extensive
def test_the_programs_made_from_types_are_those_of_the_arrays(tiger_fit_problem):
    """The pass and the linear solve on ``ahead_jobs``' types, with ``prepare``'s types
    from its lowered program: the same ``arg_types``, the same key and the same lowered
    text as on the arrays the solver calls them with (``run_lm``, and a robust loss's
    first pass for its scale, ``FitProblem.scale``)."""
    p = _problem(tiger_fit_problem, loss="huber", project_linear=True)
    prog = p.program
    assert prog.keys_lin  # the linear solve is one of the jobs
    data = (prog.view_data, prog.target_data)
    args = (*data, *(jnp.asarray(a, prog.dt) for a in (p.fus, p.targets, p.masks)))
    types = out_avals(jax.jit(prog._prepare).lower(*args))
    state, fus, delta = p.args  # the real state (and the scale's pass)
    assert arg_types(types) == arg_types(state)
    acc = prog.acc
    y = {k: jnp.asarray(np.float64(v), acc) for k, v in p.u0.items()}  # run_lm's as_dict
    lin = {k: jnp.asarray(float(p.start_point[k]), acc) for k in p.projected}
    r0 = prog.zeros_r()
    real = {
        "pass": [(y, lin, state, r0, fus, delta, jnp.asarray(False))],
        "linear": [(y, state, r0, fus, delta)],
    }
    one, no = jnp.ones((), acc), jnp.asarray(False)  # FitProblem.scale's, at y0
    real["pass"].append((p.y0, p.lin0, state, r0, jnp.asarray(p.fus, acc), one, no))
    jobs = prog.ahead_jobs(types)
    assert [name for name, _, _ in jobs] == ["pass", "linear"]
    for name, fn, ahead in jobs:
        key = program_key(name, prog, ahead)
        text = jax.jit(fn).lower(*ahead).as_text()
        for arrays in real[name]:
            assert arg_types(ahead) == arg_types(arrays)
            assert key is not None and key == program_key(name, prog, arrays)
            assert text == jax.jit(fn).lower(*arrays).as_text()


class Spy:
    """Records the thread each program is compiled (or loaded) on, and the ``Program``
    that compiled ahead; ``fail``: an exception to raise for the pass on the thread."""

    def __init__(self, monkeypatch, fail=None):
        self.calls, self.owners, self.fail = [], [], fail
        real_compile, real_ahead = _kept.compile_program, _program.compile_ahead

        def compile_program(name, *a, **kw):
            thread = threading.current_thread().name
            self.calls.append((name, thread))
            if self.fail is not None and name == "pass" and thread.startswith(_kept.COMPILING):
                raise self.fail
            return real_compile(name, *a, **kw)

        def compile_ahead(jobs, owner):
            self.owners.append(owner)
            return real_ahead(jobs, owner)

        monkeypatch.setattr(_kept, "compile_program", compile_program)  # the thread's
        monkeypatch.setattr(_program, "compile_program", compile_program)  # the caller's
        monkeypatch.setattr(_program, "compile_ahead", compile_ahead)


def _fit(tiger, **kw):
    sc, gb, truth, tg = tiger
    start = jaxfur.preset("dalmatian")
    return fit(gb, sc.lights, tg, [0.0, 1.0], start, FREE, max_steps=6, **kw)


def _same(a, b):
    assert a.params.to_dict() == b.params.to_dict()
    assert [v for _, v in a.history] == [v for _, v in b.history]  # every step's loss
    assert a.steps == b.steps and a.loss == b.loss and a.factors == b.factors
    assert a.std_errors == b.std_errors


@pytest.fixture(scope="module")
def in_order(tiger_fit_problem):
    """The fit compiled in order (no kept programs): ``(result, spy)``."""
    with pytest.MonkeyPatch.context() as mp:
        spy = Spy(mp)
        return _fit(tiger_fit_problem), spy


# --extensive (three fits of their own; the suite's time): in the default suite a fit that
# loads its programs compiled ahead ends, to the bit, where one without kept programs ends
# (tests/fitting/test_kept.py), and the CLI fit runs the compile-ahead path
@pytest.mark.extensive
def test_a_fit_compiled_ahead_ends_where_one_compiled_in_order_ends(
    tiger_fit_problem, tmp_path, monkeypatch, in_order
):
    """In order (no kept programs), then compiled ahead cold, then loaded ahead warm: the
    same parameters, every step's loss, factors and standard errors, to the bit. Ahead,
    prepare is made on the main thread and the pass and linear solve on the thread; each
    program's ``compile_times`` is its own wall time there, ``waited`` what the caller
    waited for it (at most that, once the thread's own time is spent)."""
    in_order, first = in_order
    main = threading.main_thread().name
    assert {t for _, t in first.calls} == {main} and not first.owners
    spy = Spy(monkeypatch)
    runs = []
    for kept in ("compiled", "kept"):
        spy.calls.clear()
        with keeping_programs(tmp_path):
            runs.append(_fit(tiger_fit_problem))
        _same(runs[-1], in_order)
        ahead = f"{_kept.COMPILING}-pass+linear"
        assert spy.calls == [("prepare", main), ("pass", ahead), ("linear", ahead)]
        programs = runs[-1].levels[0]["programs"]
        assert programs == {"prepare": kept, "pass": kept, "linear": kept}
        prog = spy.owners[-1]
        assert set(prog.compile_times) == set(prog.waited) == {"prepare", "pass", "linear"}
        own = prog.compile_times["prepare"]  # on the caller's thread: all of it waited for
        assert own <= prog.waited["prepare"] <= own + 0.05
        for name in ("pass", "linear"):
            assert prog.waited[name] <= prog.compile_times[name] + 0.25
    assert not [t for t in threading.enumerate() if t.name.startswith(_kept.COMPILING)]


# slow (a compile of its own); the default tier's fit covers the path that works
@pytest.mark.extensive
def test_a_failure_ahead_raises_where_the_pass_is_needed(tiger_fit_problem, tmp_path, monkeypatch):
    """The exception the pass's compile raised on the thread is raised by the fit (the same
    object), after prepare ran; the linear solve behind it is left to the caller."""
    err = RuntimeError("the pass failed to compile")
    spy = Spy(monkeypatch, fail=err)
    with keeping_programs(tmp_path), pytest.raises(RuntimeError) as e:
        _fit(tiger_fit_problem)
    assert e.value is err
    assert [n for n, _ in spy.calls] == ["prepare", "pass"]  # the linear solve: not made
    assert set(spy.owners[-1].waited) == {"prepare"}


@pytest.mark.extensive
def test_types_that_differ_are_compiled_by_the_caller(tiger_fit_problem, tmp_path, monkeypatch):
    """Where the thread compiled for other argument types than the call's (here a float32
    scale), its program is not used: the caller compiles its own, and the fit ends where
    one compiled in order ends."""
    in_order = _fit(tiger_fit_problem)
    jobs = _program.Program.ahead_jobs

    def other_types(self, state):
        out = []
        for name, fn, args in jobs(self, state):
            a = list(args)
            a[5 if name == "pass" else 4] = jax.ShapeDtypeStruct((), jnp.float32)
            out.append((name, fn, tuple(a)))
        return out

    monkeypatch.setattr(_program.Program, "ahead_jobs", other_types)
    spy = Spy(monkeypatch)
    with keeping_programs(tmp_path):
        ahead = _fit(tiger_fit_problem)
    _same(ahead, in_order)
    main = threading.main_thread().name
    assert [c for c in spy.calls if c[1] == main] == [
        ("prepare", main),
        ("pass", main),
        ("linear", main),
    ]
    assert len(spy.calls) == 5  # and the two made ahead, unused


def test_a_compiling_thread_counts_as_inside_jax():
    """The Ctrl-C policy (``cli._interrupt``): the main thread outside JAX, a thread named
    as ``_kept``'s compiling threads inside it is inside JAX (the process may end at once);
    a thread of another name is not, nor a compiling thread writing JAX's cache."""
    assert _interrupt._COMPILING == _kept.COMPILING
    src = os.path.join(os.path.dirname(jax.__file__), "_src")

    def waiting_in(filename, name):
        """A thread named ``name`` waiting inside a function of ``filename``."""
        ns = {}
        code = "def f(go, done):\n    go.set()\n    done.wait()\n"
        exec(compile(code, filename, "exec"), ns)
        go, done = threading.Event(), threading.Event()
        t = threading.Thread(target=ns["f"], args=(go, done), name=name)
        t.start()
        go.wait()
        return t, done

    here = sys._getframe()
    assert not _interrupt._in_jax_anywhere(here)
    for filename, name, inside in [
        (os.path.join(src, "compiler.py"), f"{_kept.COMPILING}-pass", True),
        (os.path.join(src, "compiler.py"), "another-thread", False),
        (os.path.join(src, "lru_cache.py"), f"{_kept.COMPILING}-pass", False),
    ]:
        t, done = waiting_in(filename, name)
        try:
            assert _interrupt._in_jax_anywhere(here) == inside, (filename, name)
        finally:
            done.set()
            t.join()
    t, done = waiting_in(os.path.join(src, "lru_cache.py"), f"{_kept.COMPILING}-pass")
    try:  # the main thread inside JAX, a compiling thread writing JAX's cache: wait
        compiler = {}
        exec(compile("import sys\ndef f():\n    return sys._getframe()\n",
                     os.path.join(src, "compiler.py"), "exec"), compiler)  # fmt: skip
        assert _interrupt._in_jax(compiler["f"]())
        assert not _interrupt._in_jax_anywhere(compiler["f"]())
    finally:
        done.set()
        t.join()


# `jaxfur fit` with kept programs, cold, whose pass traces slowly on the compiling thread
# (a sleep inside the traced function: inside JAX); it says when the main thread starts
# waiting for it (compile_all), outside JAX. A Ctrl-C then ends the process at once.
_CHILD = textwrap.dedent(
    """
    import sys, time
    from jaxfur.cli import console
    from jaxfur.fitting import _program

    real, join = _program.Program._pass, _program.Program.compile_all

    def slow_pass(self, *args):
        print("tracing the pass", file=sys.stderr, flush=True)
        time.sleep(60)
        return real(self, *args)

    def compile_all(self, *args):
        print("joining", file=sys.stderr, flush=True)
        return join(self, *args)

    _program.Program._pass = slow_pass
    _program.Program.compile_all = compile_all
    console()  # main on sys.argv[1:], as the jaxfur executable
    """
)


@pytest.mark.extensive
def test_ctrl_c_while_the_pass_compiles_ahead(tmp_path):
    """SIGINT while the pass traces on the compiling thread: exit 130 at once (not after
    the 60 s trace), one line, no traceback, no output folder."""
    from PIL import Image

    target = tmp_path / "t.png"
    Image.fromarray(np.full((36, 48, 3), 120, np.uint8)).save(target)
    scene = tmp_path / "s.toml"
    scene.write_text("[camera]\nwidth = 48\nheight = 36\n")
    out = tmp_path / "out"
    env = dict(os.environ, PYTHONPATH=str(ROOT), JAXFUR_KEEP_PROGRAMS="1")
    env["XDG_CACHE_HOME"] = str(tmp_path / "cache")  # cold: nothing kept yet
    env.pop("XLA_FLAGS", None)
    argv = ["fit", "--scene", str(scene), "--target", f"{target}:fu=0", "--params", "Kd"]
    p = subprocess.Popen(
        [sys.executable, "-c", _CHILD, *argv, "--out", str(out)],
        stderr=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        env=env,
        text=True,
    )
    # the main thread waits for the pass (outside JAX) once it traces: in compile_all, or
    # before it where the robust loss's scale needs the first residual (a photo's Huber)
    marks, err = {"tracing the pass"}, []
    while marks:
        line = p.stderr.readline()
        assert line, "".join(err)  # the child ended before it
        err.append(line)
        marks -= {m for m in marks if m in line}
    time.sleep(1.0)
    t0 = time.perf_counter()
    p.send_signal(signal.SIGINT)
    _, rest = p.communicate(timeout=120)
    waited = time.perf_counter() - t0
    text = "".join(err) + rest
    assert p.returncode == 130, text
    assert waited < 20, text  # not after the trace's 60 s
    assert "Traceback" not in text and "Fatal Python error" not in text, text
    assert text.strip().splitlines()[-1] == "jaxfur fit: interrupted; no output written", text
    assert not out.exists()


# slow (a compile of its own); the default tier's fit covers the path that works
@pytest.mark.extensive
def test_no_compile_ahead_outlives_a_failing_prepare(tiger_fit_problem, tmp_path, monkeypatch):
    """``prepare`` fails when run (bad data, say) after the pass started ahead: the error is
    raised (the same object) once the compile ahead is done, so that no compile runs on
    behind it while the process ends."""
    err = ValueError("bad data")
    real = _program.compile_program

    def compile_program(name, fn, owner, args, on_avals=None):
        compiled, kept = real(name, fn, owner, args, on_avals)
        if name != "prepare":
            return compiled, kept

        def fails(*a):
            raise err

        return fails, kept

    monkeypatch.setattr(_program, "compile_program", compile_program)
    p = _problem(tiger_fit_problem)
    with keeping_programs(tmp_path), pytest.raises(ValueError) as e:
        _ = p.state
    assert e.value is err
    ahead = p.program._ahead
    assert set(ahead) == {"pass"} and ahead["pass"].done()


# slow (a compile of its own); the default tier's CLI fit (tests/cli/test_cli_fit.py)
# runs the same path and checks the fit it ends with
@pytest.mark.extensive
def test_a_fit_compiled_ahead_from_a_placeholder_gbuffer(
    tiger_fit_problem, tmp_path, monkeypatch, in_order
):
    """``compile_fit`` on the scene's placeholder G-buffer and zero targets, then the fit
    of the real data in the same ``keeping_programs`` block: each program is made once,
    on the compile threads (the fit gets them there), and the fit ends where one compiled
    in order ends, to the bit."""
    sc, gb, truth, tg = tiger_fit_problem
    made = []
    real = _kept._kept_or_compiled

    def counted(name, *a, **kw):
        made.append((name, threading.current_thread().name))
        return real(name, *a, **kw)

    monkeypatch.setattr(_kept, "_kept_or_compiled", counted)
    start = jaxfur.preset("dalmatian")
    like = placeholder_gbuffer(sc)
    assert arg_types(like) == arg_types(gb)
    with keeping_programs(tmp_path):
        compile_fit(like, sc.lights, np.zeros(tg.shape, np.float32), [0.0, 1.0], start, FREE)
        res = _fit(tiger_fit_problem)
    _same(res, in_order[0])
    assert sorted(n for n, _ in made) == ["linear", "pass", "prepare"]
    assert all(t.startswith(_kept.COMPILING) for _, t in made)
    assert res.levels[0]["programs"] == {"prepare": "compiled", "pass": "compiled",
                                         "linear": "compiled"}  # fmt: skip
    with keeping_programs(None):  # nothing kept: nothing to share, nothing done
        compile_fit(like, sc.lights, np.zeros(tg.shape, np.float32), [0.0, 1.0], start, FREE)
    assert len(made) == 3
