"""Light reflected by the reference hair (thesis 3.1.1, equations 3.1-3.8).

Each function takes the per-pixel geometric quantities (sines, cosines, cross products)
that ``shading.py`` computes once per pixel and per light, so nothing is computed twice.
The GLSL twins in ``shaders/hair.glsl`` carry the same names.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array
from jax.typing import ArrayLike

from ._safe import Vec3, dot, eps, normalize, safe_div, safe_pow, smoothstep37


def psi_diffuse(Kd: Array, sin_TL: Array) -> Array:
    """Diffuse light of the reference hair, ``Kd sin(T, L)`` (3.1).

    Arguments:
        Kd: hair diffuse coefficient.
        sin_TL: ``|T x L|``, the sine between hair and light.

    Returns:
        ``psi_diffuse``, broadcast of the inputs (uncoloured; the albedo enters in 3.8).
    """
    return Kd * sin_TL  # (3.1)


def specular_base(
    cos_TL: Array, cos_TE: Array, sin_TL: Array, sin_TE: Array, *, convention: str
) -> tuple[Array, Array]:
    """The base of (3.2) and ``1 - base``.

    ``"goldman"`` is (3.2) as written: ``(T.L)(T.E) + sin(T,L) sin(T,E) = cos(theta_L -
    theta_E)`` of the angles to the hair, largest where ``T.E = T.L``. ``"mirror"`` is
    ``-(T.L)(T.E) + sin sin = -cos(theta_L + theta_E)`` (LeBlanc, thesis ch. 2), largest on
    the mirror cone ``T.E = -T.L``. ``1 - base = sin^2 / (1 + base)`` of the same angle,
    free of the cancellation of ``1 - cos`` near the highlight, where ``base^p`` with a
    large ``p`` is most sensitive. The base is clamped to [0, 1] only against round-off
    at the top (the exact value is a cosine); below 0 there is no lobe (``max(0, .)``).
    docs/model.md R3 (the sign), R6 (the guards).

    Arguments:
        cos_TL, cos_TE: ``T.L`` and ``T.E``.
        sin_TL, sin_TE: ``|T x L|`` and ``|T x E|``.
        convention: ``"mirror"`` (default of FurParams, revision 2) or ``"goldman"``.

    Returns:
        ``(base, 1 - base)``: the base clamped above at 1, and its complement from the sine
        form, clamped to [0, 1].
    """
    tt = cos_TL * cos_TE
    ss = sin_TL * sin_TE
    if convention == "goldman":
        base, sine = tt + ss, sin_TL * cos_TE - cos_TL * sin_TE
    else:
        base, sine = ss - tt, sin_TL * cos_TE + cos_TL * sin_TE
    base = jnp.minimum(base, 1)
    one_minus = sine * sine / (1 + jnp.maximum(base, 0))
    return base, jnp.minimum(one_minus, 1)


def psi_specular(Ks: Array, p: Array, base: Array, one_minus_base: Array) -> Array:
    """Specular light of the reference hair, ``Ks max(0, base)^p`` (3.2).

    Arguments:
        Ks: hair specular coefficient.
        p: specular exponent (> 0).
        base, one_minus_base: from ``specular_base``; the power is taken of
            ``1 - one_minus_base`` so that rounding near the highlight is not amplified by p.

    Returns:
        ``psi_specular`` (colourless), 0 where the base is not positive.
    """
    return Ks * safe_pow(base, one_minus_base, p)  # (3.2), 0 where base <= 0


def facet_cosine(L: Vec3, E: Vec3, T: Vec3, N: Vec3) -> Array:
    """``n.N`` of the fibre's mirroring facet ``n = normalize(H - (H.T) T)``,
    ``H = normalize(L + E)``: the normal of the fibre's surface (a cylinder about ``T``)
    where it mirrors ``L`` into ``E`` when ``T`` is on their mirror cone, against the
    skin's normal ``N`` (docs/model.md R34).

    ``N`` is the fallback of both normalisations (``n.N = 1``: a facet facing out), where
    ``L = -E`` (no half vector) and where ``H`` is along ``T`` (no facet); both are
    directions the lobe's base leaves at most a set of measure zero of. Clamped to
    [-1, 1] against round-off.

    Arguments:
        L, E: unit directions toward the light and the eye.
        T, N: the hair tangent (unshifted) and the surface normal, unit.

    Returns:
        ``n.N`` in [-1, 1].
    """
    H = normalize(tuple(a + b for a, b in zip(L, E)), N)
    HT = dot(H, T)
    n = normalize(tuple(h - HT * t for h, t in zip(H, T)), N)
    return jnp.clip(dot(n, N), -1, 1)


def half_angle_power(x: Array, q: Array) -> Array:
    """``((1 + x) / 2)^q = cos^(2q)(theta / 2)`` of an angle whose cosine is ``x``: the
    second lobe's facet factor (docs/model.md R34; ``x`` of ``facet_cosine``, 1 for a facet
    facing out of the coat, 0 for one facing in) and the first lobe's back-scattering
    factor (R35; ``x = K`` of ``K_dihedral``, 1 where the eye and the light are on one side
    of the hair, 0 where they face each other across it). ``q = 0`` is no factor (1, but 0
    where ``x = -1`` exactly). ``1 - base = (1 - x) / 2`` has no cancellation that matters:
    ``x`` carries an absolute rounding error of ~eps, so the factor's relative error is
    ~``q`` eps."""
    return safe_pow((1 + x) / 2, (1 - x) / 2, q)  # R34, R35


def K_dihedral(cTL: Vec3, cTE: Vec3, sin_TL: Array, sin_TE: Array) -> Array:
    """``K = (T x L).(T x E) / (|T x L| |T x E|)`` (3.4), the cosine of the dihedral angle.

    Computed from the cross products (accurate near parallel, unlike
    ``L.E - (T.L)(T.E)``). Undefined where ``T`` is parallel to ``L`` or ``E``; there
    ``K = 0`` (front and back scattering weighted equally). "Parallel" means
    ``sin(T,L) sin(T,E) <= eps``: the cross products carry an absolute rounding error of
    ~eps, so below that K would be rounding noise (and would differ between float32 and
    float64). Clamped to [-1, 1] against round-off (docs/model.md R5).

    Arguments:
        cTL, cTE: the cross products ``T x L`` and ``T x E`` (component tuples).
        sin_TL, sin_TE: their lengths.

    Returns:
        ``K`` in [-1, 1].
    """
    den = sin_TL * sin_TE
    K = safe_div(dot(cTL, cTE), den, den > eps(den), 0)
    return jnp.clip(K, -1, 1)


def f_dir(K: Array, rho_reflect: Array, rho_transmit: Array) -> Array:
    """Directional attenuation, the blend of forward and backward scattering (3.5).

    Arguments:
        K: the dihedral cosine of ``K_dihedral``.
        rho_reflect, rho_transmit: forward (K = 1) and backward (K = -1) factors.

    Returns:
        ``(1 + K)/2 rho_reflect + (1 - K)/2 rho_transmit``.
    """
    return (1 + K) / 2 * rho_reflect + (1 - K) / 2 * rho_transmit  # (3.5)


def f_surface(NL: Array, rho_surface: Array, wmin: Array, wmax: Array) -> Array:
    """Attenuation by the surface's own shadow (3.6, 3.7).

    Arguments:
        NL: ``N.L``.
        rho_surface: weight of the attenuation (0: none).
        wmin, wmax: cosines where the smoothstep starts and ends (``wmin <= wmax``; equal
            is a step).

    Returns:
        ``1 + rho_surface (smoothstep(N.L, wmin, wmax) - 1)``.
    """
    return 1 + rho_surface * (smoothstep37(NL, wmin, wmax) - 1)  # (3.6, 3.7)


def terminator_cosine(NL: Array, NE: Array, w: Array) -> Array:
    """The cosine the surface shadow (3.6, 3.7) reads: ``N.L + w (1 - clamp(N.E, 0, 1))``
    (docs/model.md R36). At a grazing view the hair seen is the coat's outer layer, which
    stands above the body and sees the light past the skin's terminator; ``w = 0`` is the
    thesis' ``N.L``. Piecewise linear: values and derivatives finite everywhere."""
    return NL + w * (1 - jnp.clip(NE, 0.0, 1.0))  # R36


def psi_hair(
    f_dir_: ArrayLike,
    f_surface_: ArrayLike,
    psi_d: ArrayLike,
    albedo: Array,
    psi_s: ArrayLike,
    tint: ArrayLike | None = None,
) -> Array:
    """``f_dir f_surface (psi_diffuse albedo + psi_specular [(1 - tint) + tint albedo])``
    (3.8).

    The diffuse term takes the albedo's colour; the specular term is white (thesis 3.2.1:
    the air-water surface reflects colourless light; docs/model.md R4) unless ``tint``
    gives part of it the albedo's colour, as light that entered a strand and left it
    again does (jaxfur's extension, R29; ``None`` or 0: white). ``albedo`` carries the
    channel axis first (``(3, ...)``), the scalars broadcast against it.

    Arguments:
        f_dir_, f_surface_: the attenuations of (3.5) and (3.6).
        psi_d, psi_s: diffuse and specular light of (3.1) and (3.2).
        albedo: ``(3, ...)`` linear RGB.
        tint: optional share in [0, 1] of the specular term coloured by the albedo.

    Returns:
        ``(3, ...)`` light reflected by the reference hair.
    """
    if tint is None:
        return f_dir_ * f_surface_ * (psi_d * albedo + psi_s)
    # psi_s [(1 - t) + t albedo] = psi_s (1 - t) + (psi_s t) albedo              (R29)
    return f_dir_ * f_surface_ * ((psi_d + psi_s * tint) * albedo + psi_s * (1 - tint))
