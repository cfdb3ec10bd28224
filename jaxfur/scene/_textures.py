"""Procedural breed textures and wetness maps for the built-in animal (thesis Figs. 4.4-4.10).

Solid textures: each atlas texel is coloured by the 3D point it maps to, so patterns are
continuous across the parts. Colours are linear RGB.
"""

from __future__ import annotations

import numpy as np

from ._animal import atlas_points

BREEDS = ("brown_dachshund", "black_dachshund", "dalmatian", "basset", "tiger")
# the texture the built-in animal wears for each preset when the scene names none
PRESET_TEXTURE = {
    "brown_dachshund": "brown_dachshund",
    "black_dachshund": "black_dachshund",
    "black_wet_dachshund": "black_dachshund",
    "basset": "basset",
    "dalmatian": "dalmatian",
    "dog": "brown_dachshund",
    "tiger": "tiger",
}


def _hash_spots(p: np.ndarray, cell: float, radius: float, seed: int) -> np.ndarray:
    """1 inside round spots centred at jittered cell centres of a 3D lattice, else 0."""
    rng = np.random.default_rng(seed)
    jitter = rng.uniform(0.2, 0.8, (64, 64, 64, 3))
    q = p / cell
    base = np.floor(q).astype(int)
    best = np.full(p.shape[:-1], np.inf)
    for d in np.ndindex(3, 3, 3):
        c = base + np.array(d) - 1
        centre = c + jitter[c[..., 0] % 64, c[..., 1] % 64, c[..., 2] % 64]
        best = np.minimum(best, np.linalg.norm(q - centre, axis=-1))
    return (best < radius).astype(float)


def breed_albedo(breed: str, size: int = 512) -> np.ndarray:
    """``(size, size, 3)`` linear albedo atlas for a breed of ``BREEDS``."""
    if breed not in BREEDS:
        raise ValueError(f"unknown breed texture {breed!r}; known: {', '.join(BREEDS)}")
    p, _ = atlas_points(size)
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    shade = 1 + 0.08 * np.sin(37 * x + 11 * z) * np.sin(23 * y)  # gentle variation
    if breed == "brown_dachshund":
        col = np.array([0.30, 0.13, 0.05]) * (1 - 0.35 * np.clip(y - 0.6, 0, 1))[..., None]
    elif breed == "black_dachshund":
        tan = (y < 0.35) | ((x > 1.3) & (y < 0.85))  # tan points: legs and muzzle
        col = np.where(tan[..., None], [0.30, 0.14, 0.05], [0.025, 0.022, 0.02])
    elif breed == "dalmatian":
        spots = _hash_spots(p, 0.16, 0.28, seed=7)
        col = np.where(spots[..., None] > 0, [0.02, 0.02, 0.02], [0.80, 0.80, 0.76])
    elif breed == "basset":
        patch = _hash_spots(p * np.array([0.5, 1.0, 1.0]), 0.5, 0.42, seed=3) * (y > 0.4)
        white = (y < 0.38) | (x > 1.35)
        col = np.where(
            white[..., None],
            [0.85, 0.82, 0.76],
            np.where(patch[..., None] > 0, [0.04, 0.03, 0.02], [0.45, 0.25, 0.10]),
        )
    else:  # tiger
        stripe = np.sin(18 * x + 4 * np.sin(7 * y) + 2 * np.sin(5 * z)) > 0.55
        belly = y < 0.42
        col = np.where(
            stripe[..., None],
            [0.02, 0.015, 0.01],
            np.where(belly[..., None], [0.85, 0.8, 0.7], [0.60, 0.25, 0.04]),
        )
    return np.clip(col * shade[..., None], 0, 1).astype(np.float32)


def height_wetness_map(size: int = 512, top: float = 1.1, bottom: float = 0.0) -> np.ndarray:
    """``(size, size)`` wetness map in [0, 1]: dark (wets first) at the top of the animal."""
    p, _ = atlas_points(size)
    return np.clip((top - p[..., 1]) / (top - bottom), 0, 1).astype(np.float32)
