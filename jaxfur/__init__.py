"""jaxfur: differentiable Dry and Wet Fake Fur shading in JAX, with a GLSL twin.

The subpackages follow the data flow, each importing only those before it:

    io       the input and output layers: checked reads, atomic writes, budgets
    model    parameters, G-buffer, the equations (docs/model.md), ``shade``
    scene    camera, meshes, the built-in animal, textures and maps, scene files, images
    gl       the GLSL twin: G-buffer pass, shading pass, realtime renderer
    render   a scene to an image on either backend; parity
    fitting  residuals, solvers, fits, standard errors, calibration
    cli      the ``jaxfur`` command

The names below are the public API, re-exported from the subpackages on first use:
``import jaxfur`` imports no JAX module, creates no array and starts no backend, so a
command's ``--help`` is instant and ``XLA_FLAGS`` set after the import still count.
"""

from ._lazy import reexport as _reexport

# subpackage -> the public names it re-exports (tests/test_api.py checks this table
# against each subpackage's own imports).
_API = {
    "model": (
        "FIELDS", "WET_FIELDS", "FurParams", "WetDry", "PRESETS", "PRESET_ALBEDO", "preset",
        "GBuffer", "Light", "comb_tangent", "decode_tangent_map", "K_dihedral", "f_dir",
        "f_surface", "psi_diffuse", "psi_hair", "psi_specular", "specular_base", "A_h",
        "alpha_f", "opacity", "local_wetness", "wetness_level", "Features", "shade",
        "lab_to_linear", "linear_to_lab", "srgb_decode", "srgb_encode", "srgb_to_lab", "to_uint8",
        "shard_rows", "native_available",
    ),
    "scene": (
        "Camera", "Mesh", "MeshError", "builtin_mesh", "load_mesh", "AnalyticScene",
        "analytic_scene", "default_lights", "SceneError", "Scene", "load_scene",
        "load_image", "save_npy", "save_png", "fit_camera", "vertex_map", "ColourFactors",
        "apply_factors", "factor_gbuffer", "load_fit_params", "load_params",
    ),
    "render": ("SSAA_FACTORS", "parity", "placeholder_gbuffer", "render_scene", "scene_gbuffer"),
    "fitting": (
        "DEFAULT_FREE", "SOLVERS", "Adam", "LevenbergMarquardt", "FitResult", "compile_fit", "fit",
        "keeping_programs", "stack_views", "BatchFitResult", "fit_batch", "Calibration",
        "calibrate", "FitProblem",
    ),
}  # fmt: skip
_WHERE = {name: sub for sub, names in _API.items() for name in names}
__all__ = sorted(_WHERE)


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("jaxfur")
    except PackageNotFoundError:  # a source tree that was never installed
        return "0+unknown"


def __getattr__(name: str):
    if name == "__version__":  # read from the package metadata on first use
        globals()[name] = value = _version()
        return value
    return _reexport(globals(), _WHERE, name)


def __dir__():
    return sorted(set(globals()) | set(__all__))
