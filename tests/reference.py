"""An independent float64 reference: the SPEC equations (revision 2) per pixel, in plain
Python ``math``.

Written from SPEC.md directly, in the SPEC's own forms (the naive power for 3.15, the
``L.E - (T.L)(T.E)`` form of 3.4), without any of the library's guards, so that it agrees
with the library only if both follow the equations. Valid at non-degenerate inputs.
Revision 2: the default lobe is the mirror cone, the drying map is read like a wetness map,
and ``Kdskin`` is interpolated with the other wet fields (jaxfur's extension), as are the
second lobe's ``Ks2``, ``p2`` and ``q2`` (R33, R34). ``tint``
(jaxfur's extension, docs/model.md R29) colours the specular lobe ``(1 - tint) + tint
albedo``, ``shift`` (R30) tilts the lobe's tangent, ``normalize(T + shift N)``, ``qK``
(R35) gathers it toward back-scattering, ``wview`` (R36) shifts the surface shadow's
cosine with the view; absent means 0.
"""

import math

# the fields the wetness function (3.20) interpolates: thesis 3.2.1's five, Kdskin and the
# second lobe's Ks2, p2 and q2 (jaxfur's extensions; docs/model.md R33, R34)
WET = ("l", "rb", "Kd", "Ks", "p", "Kdskin", "Ks2", "p2", "q2")


def _floats(v):
    return [float(x) for x in v]


def _dot(a, b):
    return sum(x * y for x, y in zip(a, b))


def _unit(a):
    n = math.sqrt(_dot(a, a))
    return [x / n for x in a]


def _sin(a, b):
    c = [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    return math.sqrt(_dot(c, c))


def smoothstep(x, a, b):  # (3.7)
    if x < a:
        return 0.0
    if x > b:
        return 1.0
    t = (x - a) / (b - a)
    return -2 * t**3 + 3 * t**2


def alpha_f(V, T, N, P):  # (3.9)-(3.15); V.N <= 0 is opaque (SPEC 2, and 4's one-sided rule)
    VN = _dot(V, N)
    if VN <= 0:
        return 1.0
    A_h = P["l"] * (P["rb"] + P["rt"]) / 2
    g = _sin(V, T) / VN
    if math.isinf(P["ni"]):
        return 1 - math.exp(-P["D"] * A_h * g)
    alpha_h = min(P["D"] * A_h * g / P["ni"], 1.0)
    return 1 - (1 - alpha_h) ** P["ni"]


def psi_hair(T, L, E, N, P, albedo, specular="mirror"):  # (3.1)-(3.8)
    sTL, sTE = _sin(T, L), _sin(T, E)
    tl, te = _dot(T, L), _dot(T, E)
    diffuse = P["Kd"] * sTL
    # jaxfur's extension (R30): the lobe sees T tilted toward N
    Ts = _unit([t + P.get("shift", 0.0) * n for t, n in zip(T, N)])
    sl, se, cl, ce = _sin(Ts, L), _sin(Ts, E), _dot(Ts, L), _dot(Ts, E)
    # SPEC 1 rev. 2: "mirror" -(T.L)(T.E) + sin sin (the default); "goldman" as printed
    base = (-cl * ce if specular == "mirror" else cl * ce) + sl * se
    spec = P["Ks"] * max(0.0, base) ** P["p"]
    K = (_dot(L, E) - tl * te) / (sTL * sTE)
    # jaxfur's extension (R35): the lobe times cos(phi / 2)^(2 qK), phi the dihedral angle
    # between the planes (T, L) and (T, E)
    spec *= math.cos(math.acos(max(-1.0, min(1.0, K))) / 2) ** (2 * P.get("qK", 0.0))
    fdir = (1 + K) / 2 * P["rho_reflect"] + (1 - K) / 2 * P["rho_transmit"]
    # jaxfur's extension (R36): the shadow's cosine shifted by wview times the view's
    # distance from the normal, 1 - N.E (N.E clamped to [0, 1])
    x = _dot(N, L) + P.get("wview", 0.0) * (1 - min(1.0, max(0.0, _dot(N, E))))
    fsurf = 1 + P["rho_surface"] * (smoothstep(x, P["wmin"], P["wmax"]) - 1)
    t = P.get("tint", 0.0)  # jaxfur's extension: the lobe's colour (1 - t) + t albedo
    # jaxfur's extension (R32): a second, white lobe of the untilted T, outside f_dir
    base2 = (-tl * te if specular == "mirror" else tl * te) + sTL * sTE
    spec2 = P.get("Ks2", 0.0) * max(0.0, base2) ** P.get("p2", 80.0)
    # jaxfur's extension (R34): times cos(beta / 2)^(2 q2), beta the angle between N and
    # the normal of the facet of the cylinder about T that mirrors L into E
    if P.get("q2", 0.0) != 0.0:
        H = _unit([a + b for a, b in zip(L, E)])
        facet = _unit([h - _dot(H, T) * t for h, t in zip(H, T)])
        beta = math.acos(max(-1.0, min(1.0, _dot(facet, N))))
        spec2 *= math.cos(beta / 2) ** (2 * P["q2"])
    return [fdir * fsurf * (diffuse * a + spec * ((1 - t) + t * a)) + fsurf * spec2 for a in albedo]


def shade_pixel(N, T, E, albedo, P, lights, skin=None, specular="mirror"):
    """lambda of (3.19) for one pixel; ``P`` a dict of FurParams fields; lights [(dir, rgb)].

    Every input is turned into Python floats first (a JAX array given here, e.g. a
    ``Light``'s direction, would otherwise make each scalar operation a JAX dispatch)."""
    N, T, E = _unit(_floats(N)), _unit(_floats(T)), _unit(_floats(E))
    albedo = _floats(albedo)
    skin = albedo if skin is None else _floats(skin)
    P = {k: (v if isinstance(v, str) else float(v)) for k, v in P.items()}
    lights = [(_floats(d), _floats(I)) for d, I in lights]
    aE = alpha_f(E, T, N, P)
    out = [0.0, 0.0, 0.0]
    for d, I in lights:
        L = _unit(d)
        aL = alpha_f(L, T, N, P)
        ph = psi_hair(T, L, E, N, P, albedo, specular)
        for c in range(3):
            lam_skin = I[c] * (1 - aL) * P["Kdskin"] * skin[c]  # (3.16), (3.17)
            lam_hair = I[c] * (1 - P["s"] * aL) * ph[c]  # (3.18)
            out[c] += aE * lam_hair + (1 - aE) * lam_skin  # (3.19)
    return out


def interpolate(dry, wet, fu):
    """(3.20) on dicts of fields: the WET fields move, the others are the dry ones."""
    return {k: (dry[k] + fu * (wet[k] - dry[k]) if k in WET else dry[k]) for k in dry}


def table_w(m255):
    """Table 3.1, piecewise linear."""
    xs, ys = [0, 100, 150, 200, 255], [1.0, 0.75, 0.5, 0.25, 0.0]
    for i in range(4):
        if m255 <= xs[i + 1]:
            t = (m255 - xs[i]) / (xs[i + 1] - xs[i])
            return ys[i] + t * (ys[i + 1] - ys[i])
    return 0.0


def local_fu(fu, m01):
    """SPEC 5.2: the local wetness of a region of map value ``m01`` (in [0, 1]). Revision 2:
    while drying, the drying map is read exactly like this, with its own values."""
    w = table_w(255 * m01)
    return min(max(1 - (1 - fu) / max(w, 1e-6), 0.0), 1.0)
