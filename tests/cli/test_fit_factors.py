"""The fitted colour factors travel with ``params.json`` (issue 11): a fit of a target
whose albedo was scaled by a known factor writes it, and ``jaxfur render --params``, a
scene's ``[fur] params``, ``score_fit.py --params`` and ``jaxfur fit --start`` read it.

One scene (the built-in dog at 48x36, no skin colour of its own: its skin is the albedo),
the target rendered with the albedo texture scaled by ``K`` by hand (``Scene.albedo * K``,
not by the code under test); the fits free ``albedo,skin`` with our LM in linear space
(closed-form factors), so they share one compiled program.
"""

import dataclasses
import importlib.util
import json
import pathlib

import numpy as np
import pytest

import jaxfur
from jaxfur.cli import main
from jaxfur.render import scene_gbuffer
from jaxfur.scene import load_scene

SCENE = "[camera]\nwidth = 48\nheight = 36\n"
K = np.array([0.5, 0.8, 1.2], np.float32)
FU = 0.5
# what the fit promises: a render of params.json within 1e-4 of the target (a quarter of
# an 8-bit level), the factors within 1e-4; regression bounds beside them in the tests
IMAGE_TOL, FACTOR_TOL = 1e-4, 1e-4


def _fit(d, out, *extra):
    args = ["fit", "--scene", str(d / "s.toml"), "--target", f"{d / 't.npy'}:fu={FU}"]
    args += ["--target-kind", "render", "--out", str(d / out), *extra]
    return main(args)


def _factors(d, out):
    return json.loads((d / out / "params.json").read_text())["factors"]


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    """The target and the first fit: from the unscaled scene and the true fur."""
    d = tmp_path_factory.mktemp("factors")
    (d / "s.toml").write_text(SCENE)
    sc = load_scene(d / "s.toml")
    fur = jaxfur.preset("tiger")
    fur.save(d / "start.json")
    gb = scene_gbuffer(dataclasses.replace(sc, albedo=sc.albedo * K))
    target = np.asarray(jaxfur.shade(gb, fur, sc.lights, fu=FU))
    np.save(d / "t.npy", target)
    assert _fit(d, "o", "--start", str(d / "start.json"), "--params", "albedo,skin") == 0
    return d, target


def test_params_json_carries_the_fitted_factors(fitted):
    d, target = fitted
    f = _factors(d, "o")
    assert set(f) == {"albedo", "skin"}  # only what was fitted
    # the skin is the albedo in this scene, so both factors are K
    np.testing.assert_allclose(f["albedo"], K, atol=FACTOR_TOL)
    np.testing.assert_allclose(f["skin"], K, atol=FACTOR_TOL)
    # regression bounds: measured 5e-8 (albedo) and 1.3e-5 (the skin, seen only between
    # the hairs: its standard error is 1.3e-5)
    assert np.abs(np.subtract(f["albedo"], K)).max() <= 1e-6
    assert np.abs(np.subtract(f["skin"], K)).max() <= 5e-5
    report = json.loads((d / "o" / "report.json").read_text())
    assert report["converged"] and report["factors"]["albedo"] == f["albedo"]


def test_render_of_params_json_reproduces_the_target(fitted, capsys):
    d, target = fitted
    args = ["render", "--scene", str(d / "s.toml"), "--params", str(d / "o" / "params.json")]
    assert main(args + ["--out", str(d / "r.png"), "--linear", str(d / "r.npy")]) == 0
    err = np.abs(np.load(d / "r.npy") - target).max()
    assert err <= IMAGE_TOL, err
    assert err <= 1e-6, err  # regression bound (measured 1.5e-8)
    # the same fur without the factors is far off (what the bug rendered)
    p = json.loads((d / "o" / "params.json").read_text())
    (d / "nofactors.json").write_text(json.dumps({k: p[k] for k in ("dry", "wet")}))
    args = ["render", "--scene", str(d / "s.toml"), "--params", str(d / "nofactors.json")]
    assert main(args + ["--out", str(d / "n.png"), "--linear", str(d / "n.npy")]) == 0
    assert np.abs(np.load(d / "n.npy") - target).max() > 0.02
    # a scene file's [fur] params dresses the scene alike
    (d / "fs.toml").write_text(SCENE + f'[fur]\nparams = "{d / "o" / "params.json"}"\n')
    args = ["render", "--scene", str(d / "fs.toml"), "--fu", str(FU)]
    assert main(args + ["--out", str(d / "f.png"), "--linear", str(d / "f.npy")]) == 0
    assert np.abs(np.load(d / "f.npy") - target).max() <= IMAGE_TOL
    # factors for another number of lights than the scene has: refused, nothing written
    p["factors"]["lights"] = [1.0, 1.0, 1.0]
    (d / "three.json").write_text(json.dumps(p))
    capsys.readouterr()
    args = ["render", "--scene", str(d / "s.toml"), "--params", str(d / "three.json")]
    assert main(args + ["--out", str(d / "x.png")]) == 2
    msg = capsys.readouterr().err
    assert "--params" in msg and "three.json" in msg and "3 factor(s)" in msg, msg
    assert not (d / "x.png").exists()


def test_score_fit_renders_params_json_with_its_factors(fitted):
    pytest.importorskip("scipy")
    d, target = fitted
    path = pathlib.Path(__file__).parents[2] / "benchmarks" / "references" / "score_fit.py"
    spec = importlib.util.spec_from_file_location("score_fit", path)
    score_fit = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(score_fit)
    args = ["--reference", str(d / "t.npy"), "--scene", str(d / "s.toml")]
    args += ["--params", str(d / "o" / "params.json"), "--fu", str(FU)]
    assert score_fit.main(args + ["--json", str(d / "score.json")]) == 0
    s = json.loads((d / "score.json").read_text())
    assert s["all"]["dE"] < 0.01 and s["all"]["dE_blurred"] < 0.01, s["all"]  # ΔE 1 is visible


def test_start_from_a_fit_keeps_and_continues_its_factors(fitted):
    d, target = fitted
    p = json.loads((d / "o" / "params.json").read_text())
    # 1. the factors free: they start from the start file's (0.7: the fit is relative to
    # them) and params.json holds their product with the fit's, K again
    p["factors"] = {"albedo": [0.7, 0.7, 0.7]}
    (d / "start07.json").write_text(json.dumps(p))
    assert _fit(d, "o2", "--start", str(d / "start07.json"), "--params", "albedo,skin") == 0
    f = _factors(d, "o2")
    np.testing.assert_allclose(f["albedo"], K, atol=FACTOR_TOL)
    np.testing.assert_allclose(f["skin"], K, atol=FACTOR_TOL)
    report = json.loads((d / "o2" / "report.json").read_text())
    assert report["start_factors"] == {"albedo": [0.7, 0.7, 0.7]}
    np.testing.assert_allclose(report["factors"]["albedo"], K, atol=FACTOR_TOL)


@pytest.mark.extensive  # another free set, another program; the default suite keeps the
# free factors' start above and the render of params.json (the scene wearing the factors)
def test_a_refit_with_fixed_factors_carries_them_on(fitted):
    """The factors not free: the scene wears them, so a refit from the first fit's
    params.json starts from the target's picture and carries them on unchanged; --truth
    reads a fit's params.json too (its factors are not compared)."""
    d, target = fitted
    o = str(d / "o" / "params.json")
    assert _fit(d, "o3", "--start", o, "--params", "Kd", "--truth", o) == 0
    report = json.loads((d / "o3" / "report.json").read_text())
    assert report["history"][0][1] < 1e-10, report["history"][0]  # the start fits already
    assert _factors(d, "o3") == _factors(d, "o")
    assert set(report["parameter_error"]) == {"dry.Kd", "wet.Kd"}
    assert max(e["rel_error"] for e in report["parameter_error"].values()) < 1e-4
