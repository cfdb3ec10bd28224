"""jaxfur: differentiable Dry and Wet Fake Fur shading in JAX.

Data flow: scene -> mesh -> G-buffer -> shade/opacity -> image -> residuals -> fit ->
params -> GLSL. Everything public is
here; the GLSL twin is ``jaxfur.gl`` (``shade_gl``, ``RealtimeRenderer`` in
``jaxfur.gl.realtime``).
"""

from .analytic import AnalyticScene, DEFAULT_LIGHTS, analytic_scene, camera_rays
from .camera import Camera
from .calibrate import Calibration, calibrate
from .colour import linear_to_lab, save_npy, save_png, srgb_decode, srgb_encode, srgb_to_lab, to_uint8
from .features import Features
from .fit import DEFAULT_FREE, FitResult, fit, stack_views
from .fit_batch import BatchFitResult, fit_batch
from .gbuffer import GBuffer, Light
from .hair import K_dihedral, f_dir, f_surface, psi_diffuse, psi_hair, psi_specular, specular_base
from .opacity import A_h, alpha_f, opacity
from .params import FIELDS, WET_FIELDS, FurParams, WetDry
from .mesh import Mesh, MeshError, builtin_mesh, load_mesh
from .presets import PRESET_ALBEDO, PRESETS, preset
from .render import SSAA_FACTORS, parity, render_scene, scene_gbuffer
from .scene import Scene, SceneError, load_scene
from .shading import shade
from .solvers import SOLVERS, Adam, LevenbergMarquardt
from .sharding import shard_rows
from .tangents import comb_tangent, decode_tangent_map
from .wetness import local_wetness, wetness_level

__version__ = "0.1.0"

__all__ = [
    "DEFAULT_FREE", "SOLVERS", "Adam", "BatchFitResult", "FitResult", "LevenbergMarquardt", "fit", "fit_batch", "stack_views", "Calibration", "calibrate", "linear_to_lab", "srgb_to_lab",
    "Camera", "Mesh", "MeshError", "SSAA_FACTORS", "Scene", "SceneError", "builtin_mesh", "load_mesh",
    "load_scene", "parity", "render_scene", "scene_gbuffer",
    "A_h", "AnalyticScene", "DEFAULT_LIGHTS", "FIELDS", "Features", "FurParams", "GBuffer",
    "K_dihedral", "Light", "PRESETS", "PRESET_ALBEDO", "WET_FIELDS", "WetDry", "alpha_f",
    "analytic_scene", "camera_rays", "comb_tangent", "decode_tangent_map", "f_dir",
    "f_surface", "local_wetness", "opacity", "preset", "psi_diffuse", "psi_hair",
    "psi_specular", "save_npy", "save_png", "shade", "specular_base", "srgb_decode",
    "shard_rows", "srgb_encode", "to_uint8", "wetness_level",
]  # fmt: skip
