"""Bounds that keep the model valid (issue 11.3): the ordered fields by reparametrisation,
unknowns on a bound reported, and a stopping rule that does not depend on the units."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxfur
from jaxfur import WetDry
from jaxfur.fitting import fit
from jaxfur.fitting._solvers import LevenbergMarquardt
from jaxfur.fitting._stepping import run_steps
from jaxfur.fitting._unknowns import (
    Unknown,
    bounds_plan,
    default_free,
    dnatural_du,
    natural,
    on_bounds,
    start_values,
    to_params_checked,
    unconstrained,
    unknowns,
)

CHAINS = unknowns(["dry.l", "wet.l", "dry.rb", "wet.rb", "rt", "wmin", "wmax"])
P = Unknown.param


@pytest.mark.parametrize("mask", range(1, 2**7, 5))  # 26 of the 127 free subsets
def test_every_iterate_is_a_valid_model(mask):
    """Whatever is free and however far the unknowns go (|u| up to 60), rt <= rb < l on
    both sides and wmin <= wmax: FurParams' own checks accept the result."""
    keys = [k for i, k in enumerate(CHAINS) if mask >> i & 1]
    base = jaxfur.WetDry.default()
    plan = bounds_plan(keys, base)
    rng = np.random.default_rng(mask)
    for scale in (1.0, 10.0, 60.0):
        u = {k: float(v) for k, v in zip(keys, scale * rng.standard_normal(len(keys)))}
        nat = natural(u, plan)
        wd = to_params_checked(nat, base)  # raises on any violated order
        for p in (wd.dry, wd.wet):
            assert float(p.rt) <= float(p.rb) < float(p.l)
            assert -1 <= float(p.wmin) <= float(p.wmax) <= 1


def test_round_trip_and_starts_on_a_bound_move_inside():
    base = jaxfur.WetDry.default()
    keys = unknowns(("l", "rb", "rt", "Kd", "rho_surface", "wmin", "wmax"))
    plan = bounds_plan(keys, base)
    nat = start_values(keys, base)
    back = natural(unconstrained(nat, plan), plan)
    for k in keys:
        assert back[k] == pytest.approx(nat[k], rel=1e-12), k
    on = {**nat, P("rho_surface"): 1.0, P("rt"): float(base.dry.rb)}  # starts on a bound
    u = unconstrained(on, plan)
    inside = natural(u, plan)
    assert 0 < inside[P("rho_surface")] < 1
    assert inside[P("rt")] < min(inside[P("rb", "dry")], inside[P("rb", "wet")])
    assert np.all(np.isfinite(list(u.values())))


def test_the_coupled_derivatives_of_the_bounds():
    """d natural / d u by central differences against JAX's forward mode (float64)."""
    base = jaxfur.WetDry.default()
    keys = unknowns(("l", "rb", "rt", "wmin", "wmax", "Ks"))
    plan = bounds_plan(keys, base)
    u = unconstrained(start_values(keys, base), plan)
    D = dnatural_du(u, plan)
    order = [p[0] for p in plan]

    def f(v):
        nat = natural(dict(zip(order, v)), plan, jnp)
        return jnp.stack([nat[k] for k in order])

    ref = np.asarray(jax.jacfwd(f)(jnp.array([u[k] for k in order])))
    assert np.max(np.abs(D - ref)) <= 1e-7 * np.max(np.abs(ref))
    assert D[order.index(P("l", "dry")), order.index(P("rb", "dry"))] != 0  # l = rb + exp(u)


def test_on_bounds_names_lower_upper_and_runaway():
    base = jaxfur.WetDry.default()
    keys = unknowns(["dry.Ks", "rho_surface", "dry.p"])
    plan = bounds_plan(keys, base)
    start = start_values(keys, base)
    u = dict(zip(keys, (np.log(1e-8), 20.0, np.log(2e5))))
    assert {k.name: v for k, v in on_bounds(u, plan, start).items()} == {
        "dry.Ks": "lower",
        "rho_surface": "upper",
        "dry.p": "runaway",
    }
    assert on_bounds(unconstrained(start, plan), plan, start) == {}


def test_default_free_sets_free_one_scale_only():
    """SPEC 5.1 / R27: never both rho_reflect and Kd's scale; with an albedo factor free,
    Kd is free only wet (the darkening), and the skin factor keeps Kdskin's dry scale."""
    render = default_free("render")
    assert "rho_reflect" not in render and "Kd" in render
    photo = default_free("photo")
    assert {"rho_surface", "wmin", "wmax", "albedo", "skin"} <= set(photo)
    assert "Kd" not in photo and "wet.Kd" in photo and "rho_reflect" not in photo
    assert "Kdskin" not in photo and "dry.Kdskin" not in photo
    # the first light stays the scale: the others' intensities are free, not all lights'
    assert "fill_lights" in photo and "lights" not in photo and "light[0]" not in photo
    with pytest.raises(ValueError, match="target kind"):
        default_free("painting")
    with pytest.raises(ValueError, match="^free: 'wet.D' cannot be fitted"):
        unknowns(("wet.D",))  # D is shared: no wet side; the library names its argument


def test_no_iterate_goes_beyond_the_parameter_files_limits():
    """A fit's params.json is always readable: an unbounded field (the dark dog's `Ks` ran
    to 2010, over the files' 1e3) stops just under its file limit, as a runaway."""
    from jaxfur.scene._params_file import FILE_LIMITS

    keys = unknowns(("l", "rb", "D", "Ks", "Kd", "p", "wet.Kdskin"))
    plan = bounds_plan(keys, WetDry.default())
    start = start_values(keys, WetDry.default())
    for xp, u in ((np, 200.0), (jnp, jnp.float32(200.0))):
        nat = natural({k: u for k in keys}, plan, xp)
        for k, v in nat.items():
            assert float(v) <= FILE_LIMITS[k.field], (k.name, float(v))
        wd = to_params_checked({k: float(v) for k, v in nat.items()}, WetDry.default())
        assert float(wd.dry.Ks) > 0.99 * FILE_LIMITS["Ks"]
    flagged = on_bounds({k: 200.0 for k in keys}, plan, start)
    assert flagged[Unknown.param("Ks", "dry")] == "runaway"
    # every value held at its file limit is named, whatever its start (wet Kdskin starts
    # at 1: 1000x its distance lies above the cap, and it went unnamed)
    nat = natural({k: 200.0 for k in keys}, plan, np)
    at_cap = [k for k in keys if float(nat[k]) >= 0.999 * FILE_LIMITS[k.field]]
    assert Unknown.param("Kdskin", "wet") in at_cap and start[Unknown.param("Kdskin", "wet")] >= 1
    assert all(flagged.get(k) in ("runaway", "upper") for k in at_cap), flagged


def test_the_lobe_terms_are_free_in_photo_fits_and_seen_from_zero():
    """The photo free set holds the specular tint (R29) and shift (R30); starting at 0,
    where a scene's program leaves them out, a fit's program still has them (its
    features follow the free set), and the shift's interval is its own [-1, 1]."""
    from jaxfur.fitting._program import _features

    photo = default_free("photo")
    assert {"tint", "shift"} <= set(photo) and not {"tint", "shift"} & set(default_free("render"))
    gb, _ = jaxfur.analytic_scene("sphere", 8)
    keys = unknowns(("tint", "shift"))
    f = _features(gb, WetDry.default(), 2, keys)
    assert f.tint and f.shift and f.specular
    (_, lo_t, hi_t), (_, lo_s, hi_s) = bounds_plan(keys, WetDry.default())
    assert (lo_t, hi_t, lo_s, hi_s) == (0.0, 1.0, -1.0, 1.0)


def test_the_second_lobe_is_free_in_photo_fits_and_starts_on():
    """The photo free set holds the second lobe (R32); from a start without it (Ks2 = 0,
    where exp's slope vanishes and p2 has no effect) Ks2 starts at OFF_AT_ZERO's value,
    the program has the term, and both are positive unknowns, dry and wet (R33)."""
    from jaxfur.fitting._program import _features
    from jaxfur.fitting._unknowns import OFF_AT_ZERO, start_values

    photo = default_free("photo")
    assert {"Ks2", "p2"} <= set(photo) and not {"Ks2", "p2"} & set(default_free("render"))
    keys = unknowns(("Ks2", "p2"))
    assert [k.name for k in keys] == ["dry.Ks2", "wet.Ks2", "dry.p2", "wet.p2"]
    base = WetDry.default()
    assert float(base.dry.Ks2) == float(base.wet.Ks2) == 0
    start = start_values(keys, base)
    assert [start[k] for k in keys] == [OFF_AT_ZERO["Ks2"]] * 2 + [80.0] * 2
    gb, _ = jaxfur.analytic_scene("sphere", 8)
    assert _features(gb, base, 2, keys).second_lobe
    assert not _features(gb, base, 2, unknowns(("Kd",))).second_lobe
    assert [(lo, hi) for _, lo, hi in bounds_plan(keys, base)] == [(0.0, math.inf)] * 4
    # its facet exponent (R34): free in photo fits too, started off 0 where exp's slope
    # vanishes, and its program has the factor
    assert "q2" in photo and "q2" not in default_free("render")
    q = unknowns(("q2",))
    assert [start_values(q, base)[k] for k in q] == [OFF_AT_ZERO["q2"]] * 2
    assert _features(gb, base, 2, q).facet and not _features(gb, base, 2, keys).facet
    # the first lobe's back-scattering exponent (R35): shared, free in photo fits, started
    # off 0, and its program has the factor
    assert "qK" in photo and "qK" not in default_free("render")
    k = unknowns(("qK",))
    assert [x.name for x in k] == ["qK"] and start_values(k, base)[k[0]] == OFF_AT_ZERO["qK"]
    assert _features(gb, base, 2, k).lobe_k and not _features(gb, base, 2, keys).lobe_k
    # the surface shadow's shift with the view (R36): shared, free in photo fits, started
    # off 0, and its program has the shift
    assert "wview" in photo and "wview" not in default_free("render")
    k = unknowns(("wview",))
    assert [x.name for x in k] == ["wview"] and start_values(k, base)[k[0]] == OFF_AT_ZERO["wview"]
    assert _features(gb, base, 2, k).view_terminator
    assert not _features(gb, base, 2, keys).view_terminator


@pytest.fixture(scope="module")
def tiger(tiger_fit_problem):
    return tiger_fit_problem


@pytest.mark.extensive  # the report's rule: test_on_bounds_names_lower_upper_and_runaway
def test_a_bound_settled_on_is_reported_and_stops_the_fit(tiger):
    """Targets without a specular term, made with the other specular convention: Ks
    crawls to its lower bound 0 (each step ~1 % of a loss already 1e-7 of the start's,
    which made the previous stopping rule run to max_steps), the fit stops and says so."""
    sc, gb, truth, _ = tiger
    conv = "goldman" if truth.dry.specular == "mirror" else "mirror"
    no_spec = jaxfur.WetDry(
        truth.dry.replace(Ks=0.0, specular=conv), truth.wet.replace(Ks=0.0, specular=conv)
    )
    tg = jnp.stack([jaxfur.shade(gb, no_spec, sc.lights, fu=f) for f in (0.0, 1.0)])
    res = fit(gb, sc.lights, tg, [0.0, 1.0], truth, free=("Kd", "Ks", "p"), max_steps=100)
    assert res.converged and res.steps < 100, res.message
    assert res.on_bounds.get("dry.Ks") == "lower" and res.on_bounds.get("wet.Ks") == "lower"
    assert any("dry.Ks sits on its lower bound" in u for u in res.undetermined)
    assert res.report()["on_bounds"] == res.on_bounds


# a whole BFGS fit (7 s); in the default suite every iterate of any solver is valid by
# construction (test_every_iterate_is_a_valid_model, unknowns out to |u| = 60)
@pytest.mark.extensive
def test_bfgs_stays_valid_where_the_truth_has_rt_equal_rb(tiger):
    """The truth sits on the order's edge (rt = rb): BFGS, which moves freely in the
    unconstrained coordinates (it wandered to rb < rt before), approaches it from inside;
    every iterate it reports is a valid FurParams."""
    sc, gb, truth, _ = tiger
    edge = jaxfur.WetDry(truth.dry.replace(rt=truth.dry.rb), truth.wet.replace(rt=truth.dry.rb))
    tg = jnp.stack([jaxfur.shade(gb, edge, sc.lights, fu=f) for f in (0.0, 1.0)])
    for solver in ("bfgs",):  # LM: test_a_bound_settled_on_is_reported_and_stops_the_fit
        res = fit(gb, sc.lights, tg, [0.0, 1.0], truth, free=("rt",), solver=solver, max_steps=80)
        p = res.params
        assert float(p.dry.rt) <= float(p.dry.rb) and float(p.wet.rt) <= float(p.wet.rb)
        assert float(p.dry.rt) == pytest.approx(float(edge.dry.rt), rel=1e-2), solver
        assert res.on_bounds.get("rt") == "upper", (solver, res.on_bounds)


def _exp_residual(y, scale):
    t = jnp.linspace(0, 3, 200)
    data = 2.0 * jnp.exp(-1.3 * t) + 0.05 * jnp.sin(17 * t)  # not exactly an exponential
    return scale * (y["a"] * jnp.exp(-y["k"] * t) - data)


def test_the_stopping_rule_does_not_depend_on_the_units():
    """The same mismatched problem with residuals in units 1e-4, 1 and 1e4 stops after the
    same number of steps at the same point (MINPACK's relative ftol/gtol and the step test
    are all free of the residuals' scale)."""
    runs = []
    for scale in (1e-4, 1.0, 1e4):
        y0 = {"a": jnp.array(1.0), "k": jnp.array(0.5)}
        scale = jnp.asarray(scale)  # an argument: one compiled step serves the three
        runs.append(run_steps(LevenbergMarquardt(), _exp_residual, y0, scale, max_steps=200))
    steps = [r.steps for r in runs]
    assert len(set(steps)) == 1 and steps[0] < 200, steps
    for r in runs[1:]:
        assert float(r.y["k"]) == pytest.approx(float(runs[0].y["k"]), rel=1e-9)


@pytest.mark.extensive
def test_png_and_npy_targets_converge_the_same_way(tiger, tmp_path):
    """A target the model cannot match exactly (another specular convention), as an 8-bit
    PNG and as a float .npy: both fits stop by the same rule, the fitted values agree to
    the quantisation (issue 11: one had ended 'converged', the other at the step limit)."""
    from jaxfur.scene import load_image

    sc, gb, truth, _ = tiger
    other = jaxfur.WetDry(
        truth.dry.replace(specular="goldman" if truth.dry.specular == "mirror" else "mirror"),
        truth.wet.replace(specular="goldman" if truth.dry.specular == "mirror" else "mirror"),
    )
    tg = np.stack([np.asarray(jaxfur.shade(gb, other, sc.lights, fu=f)) for f in (0.0, 1.0)])
    for i in range(2):
        jaxfur.save_png(tmp_path / f"t{i}.png", tg[i])
    png = np.stack(
        [
            load_image(tmp_path / f"t{i}.png", colour=True, where="t").transpose(2, 0, 1)
            for i in range(2)
        ]
    )
    res = [
        fit(gb, sc.lights, x, [0.0, 1.0], truth, free=("Kd", "Ks", "p"), max_steps=100)
        for x in (tg, png)
    ]
    assert all(r.converged for r in res), [r.message for r in res]
    for k in ("dry.Kd", "wet.Kd"):
        a, b = (float((r.params.wet if k[0] == "w" else r.params.dry).Kd) for r in res)
        assert a == pytest.approx(b, rel=2e-2), k
