"""The stiff and extreme cases of the stability suite (issue: core, item 5).

Each case is a few pixels ``(N, T, E)`` lit by one light ``L``, with parameter overrides,
and the float32-vs-float64 bound we promise for it (max abs difference; values are O(1)).
The bound is 2e-5 wherever the model is continuous at the case; the named exceptions sit
on a discontinuity of the model itself, where float32 rounding can fall on either side.
"""

import math

import numpy as np

r = np.sqrt
Z = [0, 0, 1.0]
X = [1.0, 0, 0]
Y = [0, 1.0, 0]
A = [0.3, 0.2, 0.93]
U = [1 / r(3)] * 3  # unit, but its float32 dot products with itself round past 1

CASES = {
    # name: (pixels as (N, T, E), L, overrides, f32 bound)
    "T_parallel_L": ([(Z, A, Z), (Z, A, [0.1, 0.5, 0.8])], A, {}, 2e-5),
    "T_antiparallel_L": ([(Z, [-0.3, -0.2, -0.93], Z)], A, {}, 2e-5),
    "T_parallel_E": ([(Z, A, A), (Z, [-0.3, -0.2, -0.93], A)], [0.5, 0, 0.8], {}, 2e-5),
    "T_equals_N": ([(Z, Z, [0.3, 0, 0.9]), (Y, Y, [0, 0.9, 0.3])], [0.2, 0.3, 0.9], {}, 2e-5),
    "T_equals_minus_N": ([(Z, [0, 0, -1.0], [0.3, 0, 0.9])], [0.2, 0.3, 0.9], {}, 2e-5),
    "EN_zero": ([(Z, X, Y), (Z, Y, X)], A, {}, 2e-5),
    "EN_plus_1e-8": ([(Z, X, [0, 1, 1e-8]), (Z, Y, [1, 0, 1e-8])], A, {}, 2e-5),
    "EN_minus_1e-8": ([(Z, X, [0, 1, -1e-8])], A, {}, 2e-5),
    "EN_negative": ([(Z, X, [0.3, 0.2, -0.9])], A, {}, 2e-5),
    "LN_zero": ([(Z, X, A)], Y, {}, 2e-5),
    "LN_plus_1e-8": ([(Z, X, A), (Z, Y, A)], [0, 1, 1e-8], {}, 2e-5),
    "LN_minus_1e-8": ([(Z, X, A)], [0, 1, -1e-8], {}, 2e-5),
    "LN_negative": ([(Z, X, A)], [0.2, 0.1, -0.95], {}, 2e-5),
    "dots_round_past_one": ([(U, [1, -1, 0.0], U), (U, U, U)], U, {}, 2e-5),
    "unnormalised_inputs": ([([0, 0, 3.0], [2.0, 0, 0], [0, 1e-3, 2e-3])], [0, 0, 7.0], {}, 2e-5),
    # T = X, L = Z, E = X: base = (T.L)(T.E) + sin sin = 0 * 1 + 1 * 0, exactly 0 in any precision
    "p_1e-3_base_exactly_zero": ([(Z, X, X), (Z, X, [-1.0, 0, 0])], Z, {"p": 1e-3}, 2e-5),
    "p_1_base_exactly_zero": ([(Z, X, X)], Z, {"p": 1.0}, 2e-5),
    "p_1e4_base_exactly_zero": ([(Z, X, X)], Z, {"p": 1e4}, 2e-5),
    "p_1e-3_base_clamped": ([(Z, Y, [0, -0.9, 0.3])], [0, 0.6, 0.8], {"p": 1e-3}, 2e-5),
    # base = 0 only up to rounding (0.6, 0.8 are not exact in binary): x^p with p = 1e-3 jumps
    # from 0 to ~0.96 at x = 0+, so float32 and float64 may land on either side. Bound: Ks I.
    "p_1e-3_base_rounds_to_zero": ([(Z, Y, [0, -0.8, 0.6])], [0, 0.6, 0.8], {"p": 1e-3}, 0.15),
    # base near 1 raised to p = 1e4: the power is taken of 1 - base = sin^2 / (1 + base),
    # not of base, so float32 rounding is not amplified by p (it was: 1e-5 observed before)
    "p_1e4": (
        [(Z, Y, [0, -0.8, 0.6]), (Z, Y, [0, 0.6, 0.8]), (Z, Y, [0, 0.61, 0.79])],
        [0, 0.6, 0.8],
        {"p": 1e4},
        2e-5,
    ),
    "Ks_Kd_zero": ([(Z, X, A)], [0.2, 0.3, 0.9], {"Ks": 0.0, "Kd": 0.0}, 2e-5),
    "alpha_h_1e-9_ni_1": ([(Z, X, Z)], Z, {"D": 1e-9 / 0.054, "ni": 1.0}, 2e-5),
    "alpha_h_1e-9_ni_1e6": ([(Z, X, Z)], Z, {"D": 1e-3 / 0.054, "ni": 1e6}, 2e-5),
    "alpha_h_1e-9_ni_inf": ([(Z, X, Z)], Z, {"D": 1e-9 / 0.054, "ni": math.inf}, 2e-5),
    "ni_inf": ([(Z, X, A), (Z, A, [0.4, 0, 0.9])], [0.2, 0.3, 0.9], {"ni": math.inf}, 2e-5),
    "alpha_h_above_1": ([(Z, X, Z), (Z, X, [0, 0.99, 0.14])], Z, {"D": 1e3, "ni": 1.0}, 2e-5),
    "alpha_h_above_1_ni_1e6": ([(Z, X, [0, 0.9, 0.4])], Z, {"D": 1e8, "ni": 1e6}, 2e-5),
    "wmin_equals_wmax": ([(Z, X, A), (Z, Y, A)], [0, 0.6, 0.8], {"wmin": 0.8, "wmax": 0.8}, 2e-5),
    "wmin_equals_wmax_off_edge": ([(Z, X, A)], [0, 0.6, 0.8], {"wmin": 0.3, "wmax": 0.3}, 2e-5),
    "rho_surface_zero": ([(Z, X, A)], [0, 0.6, 0.8], {"rho_surface": 0.0}, 2e-5),
    "zero_vectors": ([([0, 0, 0.0], [0, 0, 0.0], [0, 0, 0.0]), (Z, [0, 0, 0.0], A)], A, {}, 2e-5),
}


# Every case is padded to PIXELS pixels with PAD_PIXEL, a pixel away from every special
# case (T, E, L well apart, E above the surface), so that one compiled program serves all.
PIXELS = max(len(pix) for pix, *_ in CASES.values())
PAD_PIXEL = (Z, [0.8, 0.6, 0.0], [0.3, -0.4, 0.87])


def tangent_map_case():
    """A tangent map decoding to ~zero (mid-grey texels): falls back to the mesh tangent."""
    return [128 / 255] * 3, [127 / 255, 128 / 255, 128 / 255]
