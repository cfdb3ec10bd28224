"""Scenes: what the model is given. Camera, meshes (the trimesh boundary), the built-in
animal, breed textures and maps, analytic scenes, TOML scene files and image files.

The names of ``_LAZY`` (those whose modules import JAX) are imported on first use, so the
meshes, the built-in animal and the bakers of its textures import with NumPy alone: the
command line bakes the textures a scene needs in a process of its own while it imports JAX
(``_prebake``).
"""

from .._lazy import reexport as _reexport
from ._builtin import builtin_mesh as builtin_mesh
from ._builtin import vertex_map as vertex_map
from ._camera import Camera as Camera
from ._errors import SceneError as SceneError
from ._framing import fit_camera as fit_camera
from ._mesh import Mesh as Mesh
from ._mesh import MeshError as MeshError
from ._mesh import load_mesh as load_mesh

# name -> the module it is re-exported from, on first use (tests/test_api.py reads this)
_LAZY = {
    "AnalyticScene": "_analytic",
    "analytic_scene": "_analytic",
    "default_lights": "_analytic",
    "ColourFactors": "_factors",
    "apply_factors": "_factors",
    "factor_gbuffer": "_factors",
    "Scene": "_file",
    "load_scene": "_file",
    "load_image": "_images",
    "save_npy": "_images",
    "save_png": "_images",
    "load_fit_params": "_params_file",
    "load_params": "_params_file",
}


def __getattr__(name: str):
    return _reexport(globals(), _LAZY, name)


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
