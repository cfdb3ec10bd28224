"""Scenes: what the model is given. Camera, meshes (the trimesh boundary), the built-in
animal, breed textures and maps, analytic scenes, TOML scene files and image files.
"""

from ._analytic import AnalyticScene as AnalyticScene
from ._analytic import analytic_scene as analytic_scene
from ._analytic import default_lights as default_lights
from ._builtin import builtin_mesh as builtin_mesh
from ._builtin import vertex_map as vertex_map
from ._camera import Camera as Camera
from ._errors import SceneError as SceneError
from ._factors import ColourFactors as ColourFactors
from ._factors import apply_factors as apply_factors
from ._factors import factor_gbuffer as factor_gbuffer
from ._file import Scene as Scene
from ._file import load_scene as load_scene
from ._framing import fit_camera as fit_camera
from ._images import load_image as load_image
from ._images import save_npy as save_npy
from ._images import save_png as save_png
from ._mesh import Mesh as Mesh
from ._mesh import MeshError as MeshError
from ._mesh import load_mesh as load_mesh
from ._params_file import load_fit_params as load_fit_params
from ._params_file import load_params as load_params
