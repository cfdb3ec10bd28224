"""Compiled fit programs kept across runs (``fitting._kept``): the key changes with whatever
the traced program reads, a kept program computes what a fresh compile computes on other
data, and an entry that does not load is a miss."""

import contextvars
import dataclasses
import os
import threading
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxfur
from jaxfur.fitting import _kept
from jaxfur.fitting._fit import fit
from jaxfur.fitting._kept import (
    Unkeyable,
    arg_types,
    fingerprint,
    keeping_programs,
    program_key,
)
from jaxfur.fitting._problem import FitProblem
from jaxfur.model._split import ShadingSplit

FREE = ("dry.Kd", "wet.Kd", "dry.p")


def digest(x):
    return fingerprint(x).hexdigest()


@dataclasses.dataclass(frozen=True)
class Point:
    x: float
    tag: str = "a"


@pytest.mark.parametrize(
    "a, b",
    [
        (1, 1.0),  # the type counts
        (1.0, 1.0000000000000002),
        ("ab", ("a", "b")),
        ({"a": 1, "b": 2}, {"b": 2, "a": 1}),  # a dict's order is the order it is traced in
        ([1, 2], (1, 2)),
        (np.zeros(3, np.float32), np.zeros(3, np.float64)),
        (np.zeros(3), np.zeros((3, 1))),
        (np.array([0.0, 1.0]), np.array([0.0, 1.0 + 2**-52])),
        (jnp.ones(2), jnp.ones(2) * 2),
        (Point(1.0), Point(1.0, "b")),
        (Point(1.0), (1.0, "a")),
        (np.dtype("float32"), np.dtype("float64")),
        (frozenset({"a"}), frozenset({"a", "b"})),
        (jnp.asarray(1.0), jnp.asarray(np.float64(1.0))),  # weak type or not (x64)
        ((lambda k: lambda x: x * k)(2), (lambda k: lambda x: x * k)(3)),  # closures
    ],
)
def test_fingerprint_tells_apart(a, b):
    assert digest(a) != digest(b)


def test_fingerprint_is_a_function_of_the_value():
    """Equal values give equal digests: a set whatever its insertion order (its iteration
    order changes with the string hash seed between processes), a NumPy and a JAX array
    of the same bytes, a dataclass rebuilt."""
    names = [f"n{i}" for i in range(40)]
    assert digest(set(names)) == digest(set(reversed(names)))
    assert digest(np.arange(4.0)) == digest(jnp.arange(4.0, dtype=jnp.float64))
    assert digest(Point(2.0)) == digest(Point(2.0))
    assert digest(jaxfur.WetDry.default()) == digest(jaxfur.WetDry.default())


def test_fingerprint_refuses_what_it_does_not_know():
    with pytest.raises(Unkeyable):
        fingerprint({"x": object()})
    with pytest.raises(Unkeyable):
        jax.jit(lambda x: fingerprint(x) and x)(1.0)  # a tracer


def test_kept_value(tmp_path):
    """A value is made once per key while kept, every time when not."""
    calls = []

    def make(x):
        calls.append(x)
        return {"x": x}

    with keeping_programs(tmp_path):
        assert _kept.kept_value("t", (1, "a"), lambda: make(1)) == {"x": 1}
        assert _kept.kept_value("t", (1, "a"), lambda: make(1)) == {"x": 1}
        assert _kept.kept_value("t", (2, "a"), lambda: make(2)) == {"x": 2}
        assert _kept.kept_value("u", (1, "a"), lambda: make(3)) == {"x": 3}
        assert _kept.kept_value("t", object(), lambda: make(4)) == {"x": 4}  # unkeyable
    assert _kept.kept_value("t", (1, "a"), lambda: make(5)) == {"x": 5}  # not keeping
    assert calls == [1, 2, 3, 4, 5]


def _problem(tiger, targets=None, start=None, **kw):
    sc, gb, truth, tg = tiger
    start = jaxfur.preset("dalmatian") if start is None else start
    tg = tg if targets is None else targets
    return FitProblem.make(gb, sc.lights, tg, [0.0, 1.0], start, free=FREE, **kw)


def _prepare_key(p):
    prog = p.program
    args = (prog.view_data, prog.target_data, jnp.asarray(p.fus, prog.dt),
            jnp.asarray(p.targets, prog.dt), jnp.asarray(p.masks, prog.dt))  # fmt: skip
    return program_key("prepare", prog, args)


def test_the_key_follows_what_the_program_reads(tiger_fit_problem):
    """Two problems alike have one key; a different fixed start value (baked into the
    program), loss option, free set or image size gives another."""
    base = _prepare_key(_problem(tiger_fit_problem))
    assert base is not None and base == _prepare_key(_problem(tiger_fit_problem))
    d = jaxfur.preset("dalmatian")
    other_start = jaxfur.WetDry(d.dry.replace(l=d.dry.l * 1.01), d.wet)  # l is not free
    sc, gb, truth, tg = tiger_fit_problem
    small = jax.tree_util.tree_map(lambda x: x[..., :-2] if x.ndim >= 2 else x, gb)
    others = [
        _problem(tiger_fit_problem, start=other_start),
        _problem(tiger_fit_problem, blur=1.0),
        _problem(tiger_fit_problem, space="lab"),
        FitProblem.make(gb, sc.lights, tg, [0.0, 1.0], d, free=FREE[:2]),
        FitProblem.make(small, sc.lights, tg[..., :-2], [0.0, 1.0], d, free=FREE),
    ]
    keys = [_prepare_key(p) for p in others]
    assert None not in keys and len({base, *keys}) == len(keys) + 1


def _fit(tiger, targets, free=FREE):
    """A short fit (each test has its own free set, so that each compiles its own)."""
    sc, gb, truth, _ = tiger
    return fit(gb, sc.lights, targets, [0.0, 1.0], jaxfur.preset("dalmatian"), free,
               max_steps=6)  # fmt: skip


def _same(a, b):
    fa, fb = a.params.to_dict(), b.params.to_dict()
    assert fa == fb
    assert a.loss == b.loss and a.steps == b.steps


@pytest.fixture
def jax_caches_everything():
    """JAX's persistent cache (the session's) keeps every program, however quick."""
    old = jax.config.jax_persistent_cache_min_compile_time_secs
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
    yield
    jax.config.update("jax_persistent_cache_min_compile_time_secs", old)


def _no_compile(*args):
    raise AssertionError("compiled a program that was kept")


def test_a_kept_program_is_the_compiled_one_on_other_data(
    tiger_fit_problem, tmp_path, monkeypatch, jax_caches_everything
):
    """A fit keeps its programs, although JAX's cache holds them from a plain compile (an
    executable JAX loaded from its cache does not serialise whole: a kept copy fails when
    run, "Function ... not found"). A second fit, on other targets, loads them without
    compiling (compiling is made to fail) and ends where a fit without kept programs ends,
    to the bit: the targets are arguments, not constants of the kept program."""
    sc, gb, truth, tg = tiger_fit_problem
    other = tg * jnp.asarray([1.0, 0.97, 1.02], tg.dtype)[:, None, None]  # another coat colour
    fresh = _fit(tiger_fit_problem, other)  # JAX's cache holds its programs now
    with keeping_programs(tmp_path):
        _fit(tiger_fit_problem, tg)
    kept = os.listdir(tmp_path / "programs")
    assert len(kept) >= 2  # prepare and the pass (and the linear solve)
    monkeypatch.setattr(_kept, "_fresh_compile", _no_compile)
    monkeypatch.setattr(ShadingSplit, "make", _no_compile)  # the plan is kept too
    with keeping_programs(tmp_path):
        loaded = _fit(tiger_fit_problem, other)
    _same(loaded, fresh)
    assert sorted(os.listdir(tmp_path / "programs")) == sorted(kept)


@pytest.mark.extensive
def test_an_entry_that_does_not_load_is_a_miss(tiger_fit_problem, tmp_path):
    """A corrupt entry is compiled again and kept anew (JAX's cache holds the program from
    the first fit: it is compiled under a fresh name)."""
    sc, gb, truth, tg = tiger_fit_problem
    free = ("dry.Kd", "wet.Kd", "wet.p")
    with keeping_programs(tmp_path):
        first = _fit(tiger_fit_problem, tg, free)
    names = os.listdir(tmp_path / "programs")
    assert names
    for name in names:
        (tmp_path / "programs" / name).write_bytes(b"not a program")
    with keeping_programs(tmp_path):
        again = _fit(tiger_fit_problem, tg, free)
    _same(first, again)
    assert sorted(os.listdir(tmp_path / "programs")) == sorted(names)
    assert all((tmp_path / "programs" / n).read_bytes() != b"not a program" for n in names)
    with keeping_programs(tmp_path):
        loaded = _fit(tiger_fit_problem, tg, free)  # the programs kept anew run
    _same(first, loaded)


@pytest.mark.extensive
def test_a_program_kept_elsewhere_is_kept_again(tiger_fit_problem, tmp_path,
                                                jax_caches_everything):  # fmt: skip
    """JAX's cache holds a program kept in folder a: keeping it in folder b compiles it once
    more (under a name no one used), and the copy kept in b runs."""
    free = ("dry.Kd", "wet.Kd", "dry.Ks")
    sc, gb, truth, tg = tiger_fit_problem
    loaded = []
    for folder in ("a", "b"):
        with keeping_programs(tmp_path / folder):
            _fit(tiger_fit_problem, tg, free)
        with keeping_programs(tmp_path / folder):
            loaded.append(_fit(tiger_fit_problem, tg, free))
    a, b = (sorted(os.listdir(tmp_path / f / "programs")) for f in "ab")
    assert len(a) >= 2 and a == b
    _same(*loaded)


class Owner:
    """A program's owner: what it traces is ``scale``."""

    NOT_TRACED = ()

    def __init__(self, scale):
        self.scale = scale

    def fn(self, x):
        return x * self.scale


@pytest.fixture
def made(monkeypatch):
    """The programs ``_kept`` compiled or loaded (memo hits are not counted); ``gate``:
    an event the first one waits for, ``fail``: what the first one raises."""
    state = {"calls": [], "gate": None, "fail": None}
    real = _kept._kept_or_compiled

    def counted(name, *a, **kw):
        state["calls"].append(name)
        if state["gate"] is not None and len(state["calls"]) == 1:
            assert state["gate"].wait(30)
        if state["fail"] is not None and len(state["calls"]) == 1:
            raise state["fail"]
        return real(name, *a, **kw)

    monkeypatch.setattr(_kept, "_kept_or_compiled", counted)
    return state


def test_a_program_is_made_once_a_block(tmp_path, made):
    """Two owners tracing the same program get one executable in a block; another traced
    value is another program; the next block loads it from the folder; outside a block
    nothing is shared."""
    x = jnp.ones(3)
    with keeping_programs(tmp_path):
        a, kept_a = _kept.compile_program("t", Owner(2.0).fn, Owner(2.0), (x,))
        b, kept_b = _kept.compile_program("t", Owner(2.0).fn, Owner(2.0), (x,))
        c, _ = _kept.compile_program("t", Owner(3.0).fn, Owner(3.0), (x,))
    assert a is b and not kept_a and not kept_b and c is not a
    assert made["calls"] == ["t", "t"]
    np.testing.assert_array_equal(a(x), 2 * x)
    np.testing.assert_array_equal(c(x), 3 * x)
    with keeping_programs(tmp_path):
        d, kept_d = _kept.compile_program("t", Owner(2.0).fn, Owner(2.0), (x,))
    assert kept_d and d is not a and made["calls"] == ["t", "t", "t"]
    _kept.compile_program("t", Owner(2.0).fn, Owner(2.0), (x,))  # not keeping: compiled
    assert made["calls"] == ["t", "t", "t"]  # (a key needs a folder: not counted here)


def test_a_caller_waits_for_the_program_a_thread_makes(tmp_path, made):
    """The second caller waits for the first's compile and gets its executable (told its
    output types, as a loaded one is); if the first fails, the waiting caller makes it
    itself, and the first raises its own error."""
    x = jnp.ones(3)
    for fail in (None, RuntimeError("no")):
        made.update(calls=[], gate=threading.Event(), fail=fail)
        got, told = {}, []
        with keeping_programs(tmp_path / str(fail is None)):
            ctx = contextvars.copy_context()

            def first(got):
                try:
                    got["first"] = _kept.compile_program("t", Owner(2.0).fn, Owner(2.0), (x,))
                except RuntimeError as e:
                    got["first"] = e

            t = threading.Thread(target=ctx.run, args=(first, got))
            t.start()
            while not made["calls"]:  # the first is inside, held at the gate
                time.sleep(0.001)
            done = threading.Timer(0.2, made["gate"].set)
            done.start()
            second = _kept.compile_program("t", Owner(2.0).fn, Owner(2.0), (x,), told.append)
            t.join()
        if fail is None:
            assert second == got["first"] and made["calls"] == ["t"]
        else:
            assert got["first"] is fail and made["calls"] == ["t", "t"]
        np.testing.assert_array_equal(second[0](x), 2 * x)
        assert arg_types(told) == arg_types([2 * x])


def test_a_kept_program_is_not_also_in_jax_cache(tmp_path, jax_caches_everything):
    """A program compiled to be kept leaves no entry in JAX's persistent cache (one there
    would serve only a compile under a name of its own, which cannot be kept); a plain
    compile of the same function does (the check can see an entry)."""
    folder = jax.config.jax_compilation_cache_dir

    def entries(name):
        return [f for f in os.listdir(folder) if name in f] if os.path.isdir(folder) else []

    x = jnp.full(5, 3.0)
    with keeping_programs(tmp_path):
        compiled, _ = _kept.compile_program("uncached", Owner(7.0).fn, Owner(7.0), (x,))
    np.testing.assert_array_equal(compiled(x), 7 * x)
    assert entries("jaxfur_kept_uncached") == []

    def jaxfur_plain_uncached(y):
        return y * 7.0

    jax.jit(jaxfur_plain_uncached).lower(x).compile()
    assert entries("jaxfur_plain_uncached")
