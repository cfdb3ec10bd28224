import json

import jax

import jax.numpy as jnp
import numpy as np
import pytest

import jaxfur
from jaxfur.fit import fit, unknowns
from jaxfur.render import scene_gbuffer

from conftest import small_default_scene


@pytest.fixture(scope="module")
def setup():
    sc = small_default_scene(48, 36)
    gb = scene_gbuffer(sc)
    truth = jaxfur.preset("tiger")
    targets = jnp.stack([jaxfur.shade(gb, truth, sc.lights, fu=f) for f in (0.0, 1.0)])
    base = jaxfur.WetDry.default()
    start = jaxfur.WetDry(base.dry.replace(Kd=0.8, Ks=0.1, p=15.0), base.wet.replace(Kd=0.5, Ks=0.1, p=5.0))
    return sc, gb, truth, targets, start


def _value(wd, key):
    side = wd.wet if key.startswith("wet.") else wd.dry
    return float(getattr(side, key.split(".")[-1]))


def test_recovers_the_tiger_preset(setup):
    sc, gb, truth, targets, start = setup
    res = fit(gb, sc.lights, targets, [0.0, 1.0], start, free=("Kd", "Ks", "p"))
    assert res.converged and res.loss < 1e-12
    for key in unknowns(("Kd", "Ks", "p")):
        assert _value(res.params, key) == pytest.approx(_value(truth, key), rel=1e-3), key
    assert res.history and res.history[-1][1] <= res.history[0][1]


def test_noise_is_consistent_with_the_standard_errors(setup):
    sc, gb, truth, targets, start = setup
    rng = np.random.default_rng(0)
    noisy = targets + 0.01 * rng.normal(size=targets.shape).astype(np.float32) * np.asarray(gb.mask)
    res = fit(gb, sc.lights, noisy, [0.0, 1.0], start, free=("Kd", "Ks", "p"))
    for key, se in res.std_errors.items():
        assert se > 0
        assert abs(_value(res.params, key) - _value(truth, key)) <= 3 * se, key


def test_reports_what_the_images_do_not_determine(setup):
    sc, gb, truth, targets, start = setup
    res = fit(gb, sc.lights, targets, [0.0, 1.0], start, max_steps=30)
    text = " ".join(res.undetermined)
    assert "dry.l and dry.rb" in text  # l and rb enter only through A_h = l (rb + rt) / 2


@pytest.mark.parametrize("solver", ["gn", "bfgs", "adam"])
def test_other_solvers(setup, solver):
    sc, gb, truth, targets, start = setup
    start = jaxfur.WetDry(start.dry.replace(p=10.0), start.wet.replace(p=7.3))  # p is not free here: the truth
    res = fit(gb, sc.lights, targets, [0.0, 1.0], start, free=("Kd", "Ks"), solver=solver, max_steps=500 if solver == "adam" else 200)
    assert res.loss < 1e-8


def test_bad_input(setup):
    sc, gb, truth, targets, start = setup
    with pytest.raises(ValueError, match="targets have shape"):
        fit(gb, sc.lights, targets[:, :, :10], [0.0, 1.0], start)
    with pytest.raises(ValueError, match="NaN or Inf"):
        fit(gb, sc.lights, targets.at[0, 0, 5, 5].set(jnp.nan), [0.0, 1.0], start)
    with pytest.raises(ValueError, match="mask is empty"):
        fit(gb, sc.lights, targets, [0.0, 1.0], start, mask=jnp.zeros(gb.shape, bool))
    with pytest.raises(ValueError, match="cannot be fitted"):
        fit(gb, sc.lights, targets, [0.0, 1.0], start, free=("ni",))
    with pytest.raises(ValueError, match="unknown solver"):
        fit(gb, sc.lights, targets, [0.0, 1.0], start, solver="adamw")


def test_fit_command_writes_outputs_and_failure_report(tmp_path, setup):
    from jaxfur.cli import main

    sc, gb, truth, targets, start = setup
    scene = tmp_path / "s.toml"
    scene.write_text("[camera]\nwidth = 48\nheight = 36\n")
    for i, f in enumerate((0.0, 1.0)):
        np.save(tmp_path / f"t{i}.npy", np.asarray(targets[i]))
    truth.save(tmp_path / "truth.json")
    common = ["fit", "--scene", str(scene), "--target", f"{tmp_path / 't0.npy'}:fu=0", "--target", f"{tmp_path / 't1.npy'}:fu=1",
              "--params", "Kd,Ks", "--truth", str(tmp_path / "truth.json")]  # fmt: skip
    assert main(common + ["--out", str(tmp_path / "ok")]) == 0
    report = json.loads((tmp_path / "ok" / "report.json").read_text())
    assert report["converged"] and report["parameter_error"]["wet.Ks"]["rel_error"] < 1e-3
    assert (tmp_path / "ok" / "params.json").exists() and (tmp_path / "ok" / "loss.png").exists()
    # a fit that runs out of steps still writes its report, with the reason
    assert main(common + ["--out", str(tmp_path / "bad"), "--max-steps", "1"]) == 1
    report = json.loads((tmp_path / "bad" / "report.json").read_text())
    assert not report["converged"] and report["message"]
    assert not (tmp_path / "bad" / "params.json").exists()
    # a target of unknown wetness (inside (0, 1): the bounds are the limits of a sigmoid)
    np.save(tmp_path / "t2.npy", np.asarray(jaxfur.shade(gb, truth, sc.lights, fu=0.6)))
    assert main(common + ["--out", str(tmp_path / "fu"), "--target", f"{tmp_path / 't2.npy'}:fu=?0.5"]) == 0
    assert json.loads((tmp_path / "fu" / "report.json").read_text())["fu"][2] == pytest.approx(0.6, abs=1e-3)
    # wrong size and out-of-range fu
    np.save(tmp_path / "small.npy", np.zeros((3, 4, 4), np.float32))
    assert main(["fit", "--scene", str(scene), "--target", f"{tmp_path / 'small.npy'}:fu=0", "--out", str(tmp_path / "x")]) == 2
    assert main(["fit", "--scene", str(scene), "--target", f"{tmp_path / 't0.npy'}:fu=2", "--out", str(tmp_path / "x")]) == 2


def _batch_problem(b=2, size=(32, 24)):
    sc = small_default_scene(*size)
    gb = scene_gbuffer(sc)
    truths = [jaxfur.preset("tiger"), jaxfur.preset("dog")][:b]
    targets = jnp.stack([jnp.stack([jaxfur.shade(gb, t, sc.lights, fu=f) for f in (0.0, 1.0)]) for t in truths])
    gbs = jax.tree_util.tree_map(lambda x: jnp.stack([x] * b), gb)
    return sc, gbs, targets, truths


def test_batched_fits_recover_each_animal():
    from jaxfur.fit import fit_batch

    sc, gbs, targets, truths = _batch_problem()
    res = fit_batch(gbs, sc.lights, targets, jnp.array([[0.0, 1.0]] * 2), jaxfur.WetDry.default(), free=("Ks",))
    assert res.converged.all() and (res.losses < 1e-12).all()
    for p, t in zip(res.params, truths):
        assert float(p.dry.Ks) == pytest.approx(float(t.dry.Ks), rel=1e-3)
        assert float(p.wet.Ks) == pytest.approx(float(t.wet.Ks), rel=1e-3)


def test_batched_fits_sharded_over_two_host_devices():
    """XLA_FLAGS must be set before JAX starts, hence a subprocess."""
    import os
    import subprocess
    import sys
    import textwrap

    code = textwrap.dedent(
        """
        import sys
        sys.path.insert(0, "tests")
        import jax, jax.numpy as jnp, jaxfur
        from jaxfur.fit import fit_batch
        from test_fit import _batch_problem
        assert jax.device_count() == 2
        sc, gbs, targets, truths = _batch_problem()
        res = fit_batch(gbs, sc.lights, targets, jnp.array([[0.0, 1.0]] * 2), jaxfur.WetDry.default(), free=("Ks",))
        assert res.converged.all(), res
        for p, t in zip(res.params, truths):
            assert abs(float(p.wet.Ks) - float(t.wet.Ks)) < 1e-3 * float(t.wet.Ks)
        print("ok")
        """
    )
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", JAX_PLATFORMS="cpu")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    r = subprocess.run([sys.executable, "-c", code], env=env, cwd=root, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout.strip().endswith("ok")


def test_fitted_parameters_rendered_by_glsl_reproduce_the_targets(setup):
    """The fit's params.json feeds the GLSL renderer: its images match the targets to the
    parity bound plus the fit's own residual."""
    import dataclasses

    from jaxfur.gl.realtime import RealtimeRenderer

    sc, gb, truth, targets, start = setup
    res = fit(gb, sc.lights, targets, [0.0, 1.0], start, free=("Kd", "Ks", "p"))
    scene = dataclasses.replace(sc, fur=res.params)
    r = RealtimeRenderer(scene)
    try:
        m = np.asarray(gb.mask)
        for i, fu in enumerate((0.0, 1.0)):
            r.set_fu(fu)
            r.draw()
            d = np.abs(r.read() - np.asarray(targets[i]))[:, m]
            residual = np.abs(np.asarray(jaxfur.shade(gb, res.params, sc.lights, fu=fu)) - np.asarray(targets[i]))[:, m]
            assert d.max() <= 1e-4 + residual.max()
    finally:
        r.release()


def test_fits_the_wetness_of_a_target(setup):
    """A third photo at an unknown wetness: its fu is recovered with the parameters."""
    sc, gb, truth, targets, start = setup
    third = jaxfur.shade(gb, truth, sc.lights, fu=0.6)
    tg = jnp.concatenate([targets, third[None]])
    res = fit(gb, sc.lights, tg, [0.0, 1.0, 0.3], start, free=("Kd", "Ks", "p"), fit_fu=[False, False, True])
    assert res.converged
    assert res.fus[:2] == [0.0, 1.0]
    assert res.fus[2] == pytest.approx(0.6, abs=1e-3)
    assert "fu[2]" in res.std_errors and res.report()["fu"][2] == pytest.approx(0.6, abs=1e-3)


def test_several_views(setup):
    """Targets seen from two cameras: one G-buffer per target."""
    import dataclasses

    sc, gb, truth, targets, start = setup
    side = dataclasses.replace(sc, camera=dataclasses.replace(sc.camera, eye=(0.3, 1.2, 4.2)))
    gb2 = scene_gbuffer(side)
    gbs = jax.tree_util.tree_map(lambda a, b: jnp.stack([a, b]), gb, gb2)
    tg = jnp.stack([jaxfur.shade(gb, truth, sc.lights, fu=0.0), jaxfur.shade(gb2, truth, sc.lights, fu=1.0)])
    res = fit(gbs, sc.lights, tg, [0.0, 1.0], start, free=("Kd", "Ks", "p"))
    assert res.converged
    for key in unknowns(("Kd", "Ks", "p")):
        assert _value(res.params, key) == pytest.approx(_value(truth, key), rel=1e-3), key
    with pytest.raises(ValueError, match="2 G-buffers for 3 targets"):
        fit(gbs, sc.lights, jnp.concatenate([tg, tg[:1]]), [0.0, 1.0, 0.0], start)
