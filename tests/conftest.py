"""Shared test setup.

- float64 is enabled for the references (the library itself never changes jax.config);
  float32 cases build their inputs in float32 explicitly.
- Strict dtype promotion: mixing dtypes (float32 with float64, or with a weakly typed
  Python scalar's array) raises, so a test (or the library) cannot silently compute in
  another precision than the one it states.
- jaxtyping's import hook checks every shape annotation in ``jaxfur`` at run time.
- JAX's persistent compilation cache in a fresh temporary folder per session (removed at
  exit): a program compiled once (e.g. the same fit of other data) is not compiled again
  within the run; every run still starts cold. The processes the tests start (without
  x64: other programs) share another one (``XDG_CACHE_HOME`` there, which ``jaxfur fit``
  uses), so nothing is written to the user's cache folder and no rerun starts warm.
  ``jaxfur fit`` keeps no programs of its own (``JAXFUR_KEEP_PROGRAMS=0``) unless a test
  sets it.
  pytest-xdist's workers (``-n 2``) share the session's folders: a program one worker
  compiled is not compiled again by the other.
- ``--extensive`` runs the tests marked ``@pytest.mark.extensive`` (slow fits, fresh
  processes, many examples); without it they are skipped, as in optimistix's suite.
"""

import atexit
import os
import shutil
import tempfile

import jax
import jaxtyping

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_dtype_promotion", "strict")
if "JAXFUR_TESTS_CACHES" not in os.environ:  # the first process; xdist's workers inherit it
    os.environ["JAXFUR_TESTS_CACHES"] = tempfile.mkdtemp(prefix="jaxfur-tests-cache-")
    atexit.register(shutil.rmtree, os.environ["JAXFUR_TESTS_CACHES"], ignore_errors=True)
_CACHES = os.environ["JAXFUR_TESTS_CACHES"]
os.environ["XDG_CACHE_HOME"] = os.path.join(_CACHES, "subprocesses")
os.environ.pop("JAX_COMPILATION_CACHE_DIR", None)
# jaxfur fit keeps its programs only where a test asks (tests/fitting/test_kept.py, the CLI
# fit test): kept programs are compiled under names of their own, which JAX's cache of the
# session would not share with the library tests' compiles of the same programs
os.environ["JAXFUR_KEEP_PROGRAMS"] = "0"
jax.config.update("jax_compilation_cache_dir", os.path.join(_CACHES, "xla"))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
jaxtyping.install_import_hook("jaxfur", "beartype.beartype")

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from hypothesis import settings  # noqa: E402

import jaxfur  # noqa: E402

settings.register_profile("ci", max_examples=60, deadline=None, derandomize=True)
settings.register_profile("extensive", max_examples=300, deadline=None, derandomize=True)
settings.load_profile("ci")


def pytest_addoption(parser):
    parser.addoption(
        "--extensive",
        action="store_true",
        default=False,
        help="also run the slow tests marked @pytest.mark.extensive",
    )


def pytest_configure(config):
    if config.getoption("--extensive"):
        settings.load_profile("extensive")


# The files that take longest, scheduled first: pytest-xdist (--dist loadfile) hands out
# whole files in collection order, and a long file started last leaves the other worker
# idle at the end.
_HEAVY_FIRST = (  # the files' default-suite seconds (serial --durations=0, summed), largest first
    "tests/gl/test_glsl_parity.py",  # ~27
    "tests/model/test_stability.py",  # ~24
    "tests/cli/test_cli_fit.py",  # ~20
    "tests/render/test_render.py",  # ~16
    "tests/fitting/test_hoisted.py",  # ~16
    "tests/model/test_shading.py",  # ~16
    "tests/model/test_one_pass.py",  # ~16
    "tests/model/test_adjoint.py",  # ~15
    "tests/fitting/test_losses.py",  # ~12
    "tests/fitting/test_kept.py",  # ~12
    "tests/model/test_features.py",  # ~10
    "tests/model/test_cast_shadow.py",  # ~10
    "tests/fitting/test_fit.py",  # ~9
    "tests/fitting/test_normal_equations.py",  # ~9
    "tests/model/test_native.py",  # ~8
    "tests/fitting/test_stepping.py",  # ~8
    "tests/gl/test_revision2.py",  # ~7
    "tests/cli/test_cli_render.py",  # ~7
    "tests/fitting/test_bounds.py",  # ~6
    "tests/cli/test_bad_input.py",  # ~6
    "tests/fitting/test_solvers.py",  # ~6
    "tests/model/test_opacity.py",  # ~6
    "tests/fitting/test_calibrate.py",  # ~6
    "tests/fitting/test_problem.py",  # ~6
)


def pytest_collection_modifyitems(config, items):
    rank = {f: i for i, f in enumerate(_HEAVY_FIRST)}

    def key(item):
        path = item.nodeid.split("::")[0]
        return rank.get(path, len(rank))

    items.sort(key=key)  # stable: each file keeps its order
    if config.getoption("--extensive"):
        return
    skip = pytest.mark.skip(reason="slow: runs with --extensive")
    for item in items:
        if "extensive" in item.keywords:
            item.add_marker(skip)


def unit(v):
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v)


def pixel_gbuffer(N, T, E, albedo=(0.5, 0.3, 0.2), dtype=jnp.float64, **extra):
    """A G-buffer of 1 x k pixels from lists of per-pixel vectors (unnormalised is fine)."""

    def planar(vs):
        a = np.asarray(vs, np.float64).reshape(-1, 3).T  # (3, k)
        return jnp.asarray(a[:, None, :], dtype)

    k = np.asarray(N).reshape(-1, 3).shape[0]
    alb = np.broadcast_to(np.asarray(albedo, np.float64), (k, 3))
    fields = {}
    for name, v in extra.items():
        if name in ("skin", "tangent_map"):
            fields[name] = planar(v)
        elif name == "mask":
            fields[name] = jnp.asarray(np.asarray(v, bool).reshape(1, -1))
        else:
            fields[name] = jnp.asarray(np.asarray(v, np.float64).reshape(1, -1), dtype)
    return jaxfur.GBuffer(planar(N), planar(T), planar(E), planar(alb), **fields)


@pytest.fixture(scope="session")
def sphere64():
    return jaxfur.analytic_scene(
        "sphere", 24, dtype=jnp.float64, wetness="height", tangent_map=True
    )


@pytest.fixture(scope="session")
def sphere32():
    return jaxfur.analytic_scene(
        "sphere", 24, dtype=jnp.float32, wetness="height", tangent_map=True
    )


def small_default_scene(width=80, height=60):
    """The built-in default scene at a test-sized resolution (a fresh, mutable copy)."""
    import dataclasses

    from jaxfur.scene import load_scene

    sc = load_scene(None)
    sc.camera = dataclasses.replace(sc.camera, width=width, height=height)
    return sc


@pytest.fixture(scope="session")
def tiger_fit_problem():
    """The fitting tests' scene: the built-in dog at 48x36 and the tiger preset rendered
    dry and soaked; ``(scene, gbuffer, truth, targets)``."""
    from jaxfur.render import scene_gbuffer

    sc = small_default_scene(48, 36)
    gb = scene_gbuffer(sc)
    truth = jaxfur.preset("tiger")
    targets = jnp.stack([jaxfur.shade(gb, truth, sc.lights, fu=f) for f in (0.0, 1.0)])
    return sc, gb, truth, targets
