"""A pinhole camera: the one look-at basis of the package, as view and projection matrices
(OpenGL conventions, for the rasteriser) and as rays through pixel centres (for the
analytic scenes)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Camera:
    """A pinhole look-at camera (the rasteriser's, the JAX rays' and Mitsuba's exports').

    Arguments
    ---------
    eye, target, up
        Position, point looked at and up vector (scene units; ``up`` not along the view).
    fov_y
        Vertical field of view in degrees, in (0, 180).
    width, height
        Image size in pixels, 1 to 8192 each.
    near, far
        Clip planes of the rasteriser's projection, ``0 < near < far``.

    Bad values raise ``ValueError`` naming the field and what is allowed.
    """

    eye: tuple[float, float, float] = (2.5, 1.5, 3.7)
    target: tuple[float, float, float] = (0.25, 0.55, 0.0)
    up: tuple[float, float, float] = (0.0, 1.0, 0.0)
    fov_y: float = 30.0
    width: int = 512
    height: int = 384
    near: float = 0.05  # clip planes of the rasteriser's projection (scene units)
    far: float = 100.0

    def __post_init__(self):
        if not (0 < self.fov_y < 180):
            raise ValueError(f"camera.fov_y = {self.fov_y}; expected degrees in (0, 180)")
        if not (1 <= self.width <= 8192 and 1 <= self.height <= 8192):
            raise ValueError(f"camera size {self.width}x{self.height}; expected 1..8192 pixels")
        fwd = np.subtract(self.target, self.eye)
        if np.linalg.norm(fwd) == 0:
            raise ValueError("camera.eye equals camera.target")
        if np.linalg.norm(np.cross(fwd, self.up)) < 1e-9 * np.linalg.norm(fwd):
            raise ValueError("camera.up is parallel to the viewing direction")
        if not (0 < self.near < self.far < np.inf):
            raise ValueError(f"camera clip planes near = {self.near}, far = {self.far}")

    def basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Unit ``(right, up, forward)`` of the look-at frame, float64."""
        f = np.subtract(self.target, self.eye).astype(np.float64)
        f /= np.linalg.norm(f)
        r = np.cross(f, self.up)
        r /= np.linalg.norm(r)
        return r, np.cross(r, f), f

    def rays(self) -> np.ndarray:
        """Unit ray directions ``(3, height, width)`` through pixel centres, row 0 at the top
        (the pixels ``view_proj`` rasterises), float64."""
        r, u, f = self.basis()
        th = np.tan(np.radians(self.fov_y) / 2)
        xs = (2 * (np.arange(self.width) + 0.5) / self.width - 1) * th * self.width / self.height
        ys = (1 - 2 * (np.arange(self.height) + 0.5) / self.height) * th
        X, Y = np.meshgrid(xs, ys)
        d = X[None] * r[:, None, None] + Y[None] * u[:, None, None] + f[:, None, None]
        return d / np.linalg.norm(d, axis=0, keepdims=True)

    def view(self) -> np.ndarray:
        eye = np.asarray(self.eye, np.float64)
        r, u, f = self.basis()
        m = np.eye(4)
        m[0, :3], m[1, :3], m[2, :3] = r, u, -f
        m[:3, 3] = -m[:3, :3] @ eye
        return m

    def projection(self, near: float | None = None, far: float | None = None) -> np.ndarray:
        near = self.near if near is None else near
        far = self.far if far is None else far
        t = 1 / np.tan(np.radians(self.fov_y) / 2)
        a = self.width / self.height
        return np.array(
            [
                [t / a, 0, 0, 0],
                [0, t, 0, 0],
                [0, 0, (far + near) / (near - far), 2 * far * near / (near - far)],
                [0, 0, -1, 0],
            ]
        )

    def view_proj(self) -> np.ndarray:
        return self.projection() @ self.view()
