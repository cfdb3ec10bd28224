"""Cameras that frame a mesh: a view fitted to its bounds, and clip planes that hold it.

``fit_camera`` is what a scene without ``[camera] eye/target`` gets for a mesh file: the
mesh seen from ``FIT_VIEW`` (front right, above, in a y-up frame), its bounding-box centre
in the middle of the image and every vertex inside it with a margin. ``clip_planes`` picks
the rasteriser's near and far planes from the mesh's bounding sphere about the camera's
target (so they also hold while the preview orbits the target at the same distance).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ._camera import Camera

# Direction from the target toward a fitted camera's eye (y up): the built-in scene's view,
# from the animal's front right (+x head, +z its right side), a little above.
FIT_VIEW = (2.25, 0.95, 3.7)
FIT_MARGIN = 0.06  # share of the image left free on each side of the framed mesh
FIT_UP = (0.0, 1.0, 0.0)


def _unit(v) -> np.ndarray:
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v)


def fit_camera(
    positions: np.ndarray,
    *,
    width: int = 512,
    height: int = 384,
    fov_y: float = 30.0,
    view=FIT_VIEW,
    up=FIT_UP,
    margin: float = FIT_MARGIN,
) -> Camera:
    """A look-at camera that sees every vertex, the mesh centred in the image.

    The eye lies on the line through the bounding-box centre along ``view``, at the
    smallest distance where each vertex's projection stays ``margin`` (a share of the
    image) inside every edge: for a vertex at ``q`` from the centre, with camera axes
    ``r, u`` and ``d = view``, the distance ``t`` must satisfy
    ``|q.r| <= tan(fov_x / 2) (1 - 2 margin) (t - q.d)`` and the same with ``u, fov_y``.
    Two passes then shift eye and target across the view so the projected extents are
    centred.

    Arguments
    ---------
    positions : (n, 3) array
        Mesh vertices (finite).
    width, height, fov_y
        The image and the vertical field of view in degrees.
    view : (3,) sequence
        Direction from the target toward the eye.
    up : (3,) sequence
        The camera's up (not parallel to ``view``).
    margin : float in [0, 0.5)

    Returns
    -------
    Camera
        With near and far planes from ``clip_planes``.
    """
    p = np.asarray(positions, np.float64).reshape(-1, 3)
    if len(p) == 0 or not np.isfinite(p).all():
        raise ValueError("fit_camera: expected finite vertex positions")
    if not (0 <= margin < 0.5):
        raise ValueError(f"fit_camera: margin = {margin}; expected [0, 0.5)")
    d, up = _unit(view), _unit(up)
    r = np.cross(-d, up)
    if np.linalg.norm(r) < 1e-9:
        raise ValueError("fit_camera: view is parallel to up")
    r /= np.linalg.norm(r)
    u = np.cross(r, -d)
    ty = np.tan(np.radians(fov_y) / 2) * (1 - 2 * margin)
    tx = ty * width / height
    centre = (p.min(0) + p.max(0)) / 2
    for _ in range(3):
        q = p - centre
        x, y, z = q @ r, q @ u, q @ d
        t = float(np.max(np.maximum(np.abs(x) / tx, np.abs(y) / ty) + z))
        # a mesh of one point (or all along the view line) still needs a distance
        t = max(t, float(np.max(z)) + 1e-3 * max(float(np.ptp(p, 0).max()), 1e-6))
        depth = t - z  # > 0 for every vertex
        px, py = x / depth, y / depth
        shift_x = (px.max() + px.min()) / 2 * t
        shift_y = (py.max() + py.min()) / 2 * t
        centre = centre + shift_x * r + shift_y * u
    q = p - centre
    x, y, z = q @ r, q @ u, q @ d
    t = float(np.max(np.maximum(np.abs(x) / tx, np.abs(y) / ty) + z))
    t = max(t, float(np.max(z)) + 1e-3 * max(float(np.ptp(p, 0).max()), 1e-6))
    eye = centre + t * d
    cam = Camera(
        tuple(float(v) for v in eye),
        tuple(float(v) for v in centre),
        tuple(float(v) for v in up),
        float(fov_y),
        int(width),
        int(height),
    )
    return clip_planes(cam, p)


def clip_planes(camera: Camera, positions: np.ndarray) -> Camera:
    """The camera with near and far planes that hold the mesh's bounding sphere about the
    camera's target.

    With ``D`` the eye-target distance and ``R`` the largest vertex distance from the
    target: ``far = 1.05 (D + R)``, ``near = 0.95 (D - R)``, and where the eye is inside
    the sphere ``near = far / 10^4`` (24-bit depth keeps ~10^-3 of the range there).

    Arguments
    ---------
    camera : Camera
    positions : (n, 3) array

    Returns
    -------
    Camera
    """
    p = np.asarray(positions, np.float64).reshape(-1, 3)
    target, eye = np.asarray(camera.target, np.float64), np.asarray(camera.eye, np.float64)
    dist = float(np.linalg.norm(eye - target))
    radius = float(np.linalg.norm(p - target, axis=1).max()) if len(p) else 0.0
    far = 1.05 * (dist + radius)
    near = max(0.95 * (dist - radius), far * 1e-4)
    return dataclasses.replace(camera, near=near, far=far)
