import jax.numpy as jnp
import numpy as np

from jaxfur import comb_tangent, decode_tangent_map


def test_decode_axes():
    """R = X, G = Y, B = Z, [0, 255] -> [-1, 1] (thesis 3.1.4)."""
    rgb = (
        jnp.asarray([[255, 128, 128], [128, 255, 128], [128, 128, 0], [0, 0, 255]], jnp.float64).T
        / 255
    )
    fb = jnp.zeros((3, 4))
    T = np.asarray(decode_tangent_map(rgb, fb))
    np.testing.assert_allclose(
        T[:, 0], np.array([1, 1 / 255, 1 / 255]) / np.linalg.norm([1, 1 / 255, 1 / 255])
    )
    assert T[1, 1] > 0.9999 and T[2, 2] < -0.9999
    np.testing.assert_allclose(T[:, 3], np.array([-1, -1, 1]) / np.sqrt(3))
    np.testing.assert_allclose(np.linalg.norm(T, axis=0), 1.0)


def test_zero_decoded_tangent_falls_back():
    rgb = jnp.asarray([[128, 128, 128], [127.5, 127.5, 127.5]], jnp.float64).T / 255
    fb = jnp.asarray([[0, 1.0, 0], [0, 0, 1.0]]).T
    np.testing.assert_array_equal(np.asarray(decode_tangent_map(rgb, fb)), np.asarray(fb))


def test_comb_projects_onto_tangent_plane():
    N = jnp.asarray([[0, 0, 1.0], [1.0, 0, 0], [0, -1.0, 0]]).T
    T = np.asarray(comb_tangent(N, jnp.asarray([0.0, -1.0, 0.5])))
    np.testing.assert_allclose(np.einsum("ik,ik->k", T, np.asarray(N)), 0, atol=1e-12)
    np.testing.assert_allclose(T[:, 0], [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(T[:, 2], [0, 0, 1], atol=1e-12)  # (0,-1,.5) - 1 * (0,-1,0)
    # comb parallel to N: hair stands up
    up = np.asarray(comb_tangent(N, jnp.asarray([0.0, 0.0, 2.0])))
    np.testing.assert_allclose(up[:, 0], [0, 0, 1], atol=1e-12)


def test_lift_tilts_toward_normal():
    N = jnp.asarray([0, 0, 1.0]).reshape(3, 1)
    T = np.asarray(comb_tangent(N, jnp.asarray([1.0, 0, 0]), lift=1.0))[:, 0]
    np.testing.assert_allclose(T, [1 / np.sqrt(2), 0, 1 / np.sqrt(2)])


def test_analytic_scenes_comb_by_the_same_rule():
    """scene._analytic._comb (float64 NumPy) is comb_tangent's rule with its constant: the
    same tangents, including projections just above and below COMB_MIN_LENGTH."""
    from jaxfur.model._tangents import COMB_MIN_LENGTH
    from jaxfur.scene._analytic import _comb

    rng = np.random.default_rng(3)
    c = np.array([0.0, -1.0, 0.0])
    N = rng.normal(size=(3, 1, 40))
    # the last four normals put the projection of c at 0.5, 2 x and 0.5 x the threshold, 0
    for i, s in enumerate((2 * COMB_MIN_LENGTH, 0.5 * COMB_MIN_LENGTH, 0.0, 0.5)):
        N[:, 0, -1 - i] = [s, -np.sqrt(1 - s * s), 0.0]
    N /= np.linalg.norm(N, axis=0, keepdims=True)
    for lift in (0.0, 0.15):
        ref = np.asarray(comb_tangent(jnp.asarray(N), jnp.asarray(c), lift=lift))
        np.testing.assert_allclose(_comb(N, c, lift), ref, atol=1e-12)
    np.testing.assert_allclose(_comb(N, c, 0.0)[:, 0, -2], N[:, 0, -2])  # below: T = N
    assert abs(np.dot(_comb(N, c, 0.0)[:, 0, -1], N[:, 0, -1])) < 1e-12  # above: in plane
