"""Many independent fits as one batched (and sharded) solve."""

import equinox as eqx
import jax
import jax.numpy as jnp
import pytest
from conftest import small_default_scene

import jaxfur
from jaxfur.fitting import fit_batch
from jaxfur.render import scene_gbuffer


def _batch_problem(b=2, size=(32, 24)):
    sc = small_default_scene(*size)
    gb = scene_gbuffer(sc)
    truths = [jaxfur.preset("tiger"), jaxfur.preset("dog")][:b]
    targets = jnp.stack(
        [jnp.stack([jaxfur.shade(gb, t, sc.lights, fu=f) for f in (0.0, 1.0)]) for t in truths]
    )
    gbs = jax.tree_util.tree_map(lambda x: jnp.stack([x] * b), gb)
    return sc, gbs, targets, truths


@pytest.fixture(scope="module")
def ks_batch():
    """Ks of the tiger and the dog, one batched fit: run once, read by two tests."""
    sc, gbs, targets, truths = _batch_problem()
    fus = jnp.array([[0.0, 1.0]] * 2)
    res = fit_batch(gbs, sc.lights, targets, fus, jaxfur.WetDry.default(), free=("Ks",))
    return (sc, gbs, targets, truths, fus), res


# The batched fit itself runs in the default suite through the CLI (test_cli_fit.py's
# test_fit_batch_command: the same two animals, recovery and standard errors per fit).
@pytest.mark.extensive
def test_batched_fits_recover_each_animal(ks_batch):
    (sc, gbs, targets, truths, fus), res = ks_batch
    assert res.converged.all() and (res.losses < 1e-12).all()
    for p, t in zip(res.params, truths):
        assert float(p.dry.Ks) == pytest.approx(float(t.dry.Ks), rel=1e-3)
        assert float(p.wet.Ks) == pytest.approx(float(t.wet.Ks), rel=1e-3)


@pytest.mark.extensive
def test_batched_fits_sharded_over_two_host_devices():
    """XLA_FLAGS must be set before JAX starts, hence a subprocess."""
    import os
    import subprocess
    import sys
    import textwrap

    code = textwrap.dedent(
        """
        import sys
        sys.path[:0] = ["tests/fitting", "tests"]
        import jax, jax.numpy as jnp, jaxfur
        from jaxfur.fitting import fit_batch
        from test_fit_batch import _batch_problem
        assert jax.device_count() == 2
        sc, gbs, targets, truths = _batch_problem()
        res = fit_batch(gbs, sc.lights, targets, jnp.array([[0.0, 1.0]] * 2),
                        jaxfur.WetDry.default(), free=("Ks",))
        assert res.converged.all(), res
        for p, t in zip(res.params, truths):
            assert abs(float(p.wet.Ks) - float(t.wet.Ks)) < 1e-3 * float(t.wet.Ks)
        print("ok")
        """
    )
    env = dict(
        os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", JAX_PLATFORMS="cpu"
    )
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    r = subprocess.run(
        [sys.executable, "-c", code], env=env, cwd=root, capture_output=True, text=True, timeout=600
    )
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout.strip().endswith("ok")


@pytest.mark.extensive
def test_batch_reports_standard_errors_per_fit(ks_batch):
    (sc, gbs, targets, truths, fus), res = ks_batch
    for f, t in zip(res.fits, truths):
        assert f.converged and f.message == "converged"
        assert set(f.std_errors) == {"dry.Ks", "wet.Ks"}
        rep = f.report(t)
        assert rep["parameter_error"]["wet.Ks"]["rel_error"] < 1e-3


def test_batch_bad_input():
    """Checked before any problem is built: no fit runs."""
    sc, gbs, targets, truths = _batch_problem()
    fus = jnp.array([[0.0, 1.0]] * 2)
    with pytest.raises(ValueError, match="expected \\(b, n, 3, h, w\\)"):
        fit_batch(gbs, sc.lights, targets[0], fus, jaxfur.WetDry.default())
    with pytest.raises(ValueError, match="NaN or Inf"):
        fit_batch(
            gbs, sc.lights, targets.at[1, 0, 0, 3, 3].set(jnp.inf), fus, jaxfur.WetDry.default()
        )
    empty = eqx.tree_at(lambda g: g.mask, gbs, gbs.mask.at[1].set(False))
    with pytest.raises(ValueError, match="fit 1: the mask is empty"):
        fit_batch(empty, sc.lights, targets, fus, jaxfur.WetDry.default())
