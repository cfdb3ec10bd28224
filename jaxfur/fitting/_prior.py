"""A prior on the wet / dry ratios: the thesis' measured wetness changes (Table 4.2).

The images fix some wet changes well and others hardly at all. ``l, rb`` and ``D`` enter
only as the coverage ``D·A_h`` (3.13): the images fix at most the coverage's wet / dry
ratio, not how the length and the radius share it, and on a strand dog even that ratio
only weakly (README, *Fitting*: the wet skin factor takes up what the coverage does not
show). On a dark coat the hair diffuse carries 0.1–2 % of the light, and ``wet.Kd``
multiplies almost nothing. Left to the images, such a ratio lands wherever the model's
mismatch pushes it (``wet.Kd`` 5.9 on the dark strand dog). The prior gives it the
thesis' value where the images say nothing, and moves a ratio they determine by little:

    r_f = (log(V_wet / V_dry) − log ratio_f) / sigma_f,      f in (l, rb, Kd)

added to the images' loss ``f = ½ Σ r²`` as ``s² · ½ Σ r_f²``, where ``s² = 2 f / n_eff`` is
the images' mean squared residual over the residuals that see the unknowns, at the accepted
point of each step (empirical Bayes: the images' mismatch taken as their noise, as
``_identifiability`` reads the standard errors; updated with the point, as the robust
loss's weights are), and at least ``S_MIN²``. So a ratio the images determine to a standard
error ``se`` (in log) is pulled by about ``(se / sigma)²`` of its distance to the thesis'
value, and one they do not determine goes to it.

``sigma`` says how far the thesis' values are known to hold: the hair swells 15–20 % in
radius and lengthens up to 2 % (3.2.1); the darkening is a photograph's measurement
(Table 4.2, 4.1). The thesis' ``Ks`` +30 % and ``p`` −27 % have no prior: the highlights
determine the lobe to a few percent, and a strand coat's wet cuticle, smoother, sharpens
it (the fitted ``p`` doubles wet on every strand reference, four of a 0.25 sigma from the
thesis' value; with those two priors as well the ten references score as without them,
mean blurred ΔE 2.459 against 2.455). The wet skin factor and the second lobe are jaxfur's
extensions, with no measured ratio.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..model._params import WET_FIELDS, WET_RATIOS
from ._unknowns import Unknown, natural

PRIORS = ("thesis", "none")
# log-ratio standard deviations of the thesis' prior (module doc)
THESIS_SIGMA = {"l": 0.05, "rb": 0.10, "Kd": 0.25}
_FD_STEP = 1e-6  # central differences of the natural values, in unconstrained units
# the least noise the prior's weight assumes, in loss units (CIELAB / 100: a tenth of a
# ΔE*ab; linear: about an 8-bit step's rounding): a target the model meets exactly
# (f -> 0) still has its undetermined ratios decided by the prior
S_MIN = 1e-3


def prior_weight(f: float, n_eff: int) -> float:
    """``s²`` (module doc): the prior's weight in the images' loss units."""
    return max(2.0 * float(f) / max(int(n_eff), 1), S_MIN**2)


@dataclass(frozen=True)
class Prior:
    """Gaussian priors on ``log(V_wet / V_dry)`` of some wet-varying fields.

    Arguments
    ---------
    fields
        ``WET_FIELDS`` names.
    ratios
        The prior's wet / dry ratio of each (> 0).
    sigmas
        Its standard deviation in log (> 0).
    """

    fields: tuple
    ratios: tuple
    sigmas: tuple

    def __post_init__(self):
        if not len(self.fields) == len(self.ratios) == len(self.sigmas):
            raise ValueError(
                f"Prior: {len(self.fields)} fields, {len(self.ratios)} ratios and "
                f"{len(self.sigmas)} sigmas: expected one of each per field"
            )
        for f, r, s in zip(self.fields, self.ratios, self.sigmas):
            if f not in WET_FIELDS:
                raise ValueError(f"Prior: field {f!r} does not vary with wetness {WET_FIELDS}")
            if not (0 < r < math.inf and 0 < s < math.inf):
                raise ValueError(f"Prior: {f} ratio {r!r}, sigma {s!r}: expected finite and > 0")

    @staticmethod
    def thesis() -> Prior:
        """The thesis' ratios (``WET_RATIOS``) with ``THESIS_SIGMA``."""
        f = tuple(THESIS_SIGMA)
        return Prior(f, tuple(WET_RATIOS[k] for k in f), tuple(THESIS_SIGMA[k] for k in f))

    def describe(self) -> dict:
        """What ``report.json`` records of it."""
        return {
            f: {"ratio": r, "sigma": s} for f, r, s in zip(self.fields, self.ratios, self.sigmas)
        }


def prior_of(prior, target_kind: str, solver) -> Prior | None:
    """The prior a fit uses.

    Arguments
    ---------
    prior
        ``"thesis"``, ``"none"``, a ``Prior``, or ``None``: the default, the thesis' for a
        fit to a photograph (``target_kind="photo"``) by our LM (``solver="lm"``), none
        otherwise.
    target_kind, solver
        ``fit``'s.

    Returns
    -------
    The ``Prior``, or ``None``. A prior with a solver other than our LM raises
    ``ValueError`` (only our LM adds its normal equations).
    """
    if prior is None:
        return Prior.thesis() if target_kind == "photo" and solver == "lm" else None
    if isinstance(prior, str):
        if prior not in PRIORS:
            raise ValueError(f"prior = {prior!r}: choose one of {PRIORS}")
        if prior == "none":
            return None
        prior = Prior.thesis()
    if not isinstance(prior, Prior):
        raise ValueError(f"prior = {prior!r}: expected one of {PRIORS} or a Prior")
    if solver != "lm":
        raise ValueError(
            f"prior with solver = {solver!r}: only our Levenberg-Marquardt ('lm') fits with "
            "a prior; pass prior='none'"
        )
    return prior


class PriorTerm:
    """A ``Prior`` on one ``FitProblem``: its residuals and their Jacobian in the moved
    unknowns (unconstrained), on the host in float64.

    Arguments
    ---------
    prior
        The ``Prior``.
    keys
        The moved unknowns, in the solver's order.
    plan
        Their ``bounds_plan``.
    start
        The start ``WetDry``: the sides not moved keep its values.
    """

    def __init__(self, prior: Prior, keys, plan, start):
        self.keys = list(keys)
        self.plan = plan
        moved = {(k.field, k.side) for k in self.keys if k.is_param}
        self.rows = []  # (field, log ratio, sigma) of the fields with a side moved
        self.fixed = {}  # (field, side): the value of a side not moved
        for f, ratio, sigma in zip(prior.fields, prior.ratios, prior.sigmas):
            if not ({(f, "dry"), (f, "wet")} & moved):
                continue  # constant: no gradient, nothing to add
            self.rows.append((f, math.log(ratio), float(sigma)))
            for side in ("dry", "wet"):
                if (f, side) not in moved:
                    self.fixed[(f, side)] = float(getattr(getattr(start, side), f))

        # the unknowns the ratios read: each field's own sides, and the radius's for the
        # length (``l = rb (1 + exp(u))``: the one bound of a wet field read from another
        # wet field; ``rb``'s own come from fixed values, ``unknowns.bounds_plan``)
        fields = {f for f, _, _ in self.rows}
        fields |= {"rb"} if "l" in fields else set()
        self.columns = [j for j, k in enumerate(self.keys) if k.is_param and k.field in fields]

    def __bool__(self) -> bool:
        return bool(self.rows)

    def _ratios(self, U) -> dict:
        """``{field: V_wet / V_dry}`` at each row of ``U`` (``(b, k)``): ``(b,)`` arrays,
        through one ``natural`` of the whole batch (elementwise in numpy)."""
        nat = natural(dict(zip(self.keys, np.asarray(U, np.float64).T)), self.plan)

        def value(f, side):
            k = Unknown.param(f, side)
            return nat[k] if k in nat else self.fixed[(f, side)]

        return {f: value(f, "wet") / value(f, "dry") for f, _, _ in self.rows}

    def _residuals(self, U) -> np.ndarray:
        """``r_f`` (module doc) at each row of ``U``: ``(b, n_rows)``."""
        q = self._ratios(U)
        return np.stack([(np.log(q[f]) - lr) / s for f, lr, s in self.rows], axis=1)

    def ratios(self, u) -> dict:
        """``{field: V_wet / V_dry}`` at the unconstrained point ``u`` (``(k,)``)."""
        q = self._ratios(np.asarray(u, np.float64)[None])
        return {f: float(v[0]) for f, v in q.items()}

    def residual(self, u) -> np.ndarray:
        """``r_f`` (module doc) at ``u``."""
        return self._residuals(np.asarray(u, np.float64)[None])[0]

    def gram(self, u) -> tuple[np.ndarray, float]:
        """``([J r]ᵀ [J r], ½ |r|²)`` at ``u``: ``(k + 1, k + 1)`` as the pass's ``G``.
        ``J`` by central differences in the columns the ratios read, all of them (and
        ``r``) from one batched evaluation."""
        u = np.asarray(u, np.float64)
        steps = np.zeros((2 * len(self.columns), len(u)))
        for i, j in enumerate(self.columns):
            steps[2 * i, j], steps[2 * i + 1, j] = _FD_STEP, -_FD_STEP
        R = self._residuals(np.concatenate([u[None], u + steps]))
        r = R[0]
        J = np.zeros((len(r), len(u)))
        J[:, self.columns] = ((R[1::2] - R[2::2]) / (2 * _FD_STEP)).T
        A = np.concatenate([J, r[:, None]], axis=1)
        return A.T @ A, 0.5 * float(r @ r)
