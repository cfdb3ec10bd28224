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
