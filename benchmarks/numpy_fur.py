"""The baseline: the same equations as a user would write them in plain NumPy.

Interleaved ``(h, w, 3)`` arrays, ``np.cross`` / ``np.linalg.norm``, the thesis' formulas
as printed (the naive power of 3.15), small epsilons against division by zero. float32.
Used only by the benchmarks, as the "what a user would write" reference point.
"""

import numpy as np


def _unit(v):
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def shade_numpy(N, T, E, albedo, params: dict, lights, dtype=np.float32):
    """``N, T, E, albedo``: (h, w, 3); ``params``: FurParams fields; ``lights``: [(dir, rgb)]."""
    P = {k: dtype(v) for k, v in params.items()}
    N, T, E = _unit(N.astype(dtype)), _unit(T.astype(dtype)), _unit(E.astype(dtype))
    albedo = albedo.astype(dtype)
    A_h = P["l"] * (P["rb"] + P["rt"]) / 2

    def alpha_f(V):
        VN = np.sum(V * N, axis=-1)
        g = np.linalg.norm(np.cross(V, T), axis=-1) / np.maximum(VN, 1e-12)
        alpha_h = np.clip(P["D"] * A_h * g / P["ni"], 0, 1)
        return np.where(VN > 0, 1 - (1 - alpha_h) ** P["ni"], 1)

    aE = alpha_f(E)
    TE = np.sum(T * E, axis=-1)
    sTE = np.linalg.norm(np.cross(T, E), axis=-1)
    out = np.zeros_like(albedo)
    for d, I in lights:
        L = _unit(np.asarray(d, dtype))
        Lb = np.broadcast_to(L, T.shape)
        TL = T @ L
        sTL = np.linalg.norm(np.cross(T, Lb), axis=-1)
        diffuse = P["Kd"] * sTL
        spec = P["Ks"] * np.maximum(0, TL * TE + sTL * sTE) ** P["p"]
        K = (E @ L - TL * TE) / np.maximum(sTL * sTE, 1e-12)
        fdir = (1 + K) / 2 * P["rho_reflect"] + (1 - K) / 2 * P["rho_transmit"]
        t = np.clip((N @ L - P["wmin"]) / (P["wmax"] - P["wmin"]), 0, 1)
        fsurf = 1 + P["rho_surface"] * (3 * t**2 - 2 * t**3 - 1)
        psi_hair = (fdir * fsurf)[..., None] * (diffuse[..., None] * albedo + spec[..., None])
        aL = alpha_f(Lb)
        lam_skin = (1 - aL)[..., None] * P["Kdskin"] * albedo
        lam_hair = (1 - P["s"] * aL)[..., None] * psi_hair
        out += np.asarray(I, dtype) * (aE[..., None] * lam_hair + (1 - aE)[..., None] * lam_skin)
    return out
