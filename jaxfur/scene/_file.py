"""Scene files (TOML): mesh, textures, camera, lights and fur, with defaults for everything.

    [mesh]      path = "dog.obj" | builtin = "dachshund"; albedo = "dalmatian" | "fur.png";
                tangent_map = "t.png"; wetness_map = "w.png" | "height"; drying_map = ...
    [camera]    eye, target, up, fov_y, width, height
    [[lights]]  direction, color
    [fur]       preset = "tiger" | params = "fits/x/params.json"; fu; comb; lift

Relative paths are relative to the scene file. An unknown section or key is an error that
names it; an empty (or absent) scene is the built-in wet-dog default.
"""

from __future__ import annotations

import functools
import os
import tomllib
from dataclasses import dataclass, field

import numpy as np

from ..model._gbuffer import Light
from ..model._params import WetDry, check_fu
from ..model._presets import PRESET_ALBEDO, preset
from ._camera import Camera
from ._errors import SceneError
from ._images import load_image
from ._mesh import Mesh, builtin_mesh, load_mesh
from ._textures import BREEDS, PRESET_TEXTURE, breed_albedo, height_wetness_map

ATLAS_SIZE = 512
_KEYS = {
    "mesh": {"path", "builtin", "albedo", "tangent_map", "wetness_map", "drying_map"},
    "camera": {"eye", "target", "up", "fov_y", "width", "height"},
    "lights": {"direction", "color"},
    "fur": {"preset", "params", "fu", "comb", "lift"},
}
# (direction toward the light, colour) of the default scene; Light objects per call.
_DEFAULT_SCENE_LIGHTS = (
    ((0.4, 0.8, 0.6), (1.0, 0.96, 0.9)),
    ((-0.8, 0.3, -0.5), (0.35, 0.38, 0.45)),
)


@dataclass
class Scene:
    mesh: Mesh
    camera: Camera
    lights: tuple[Light, ...]
    fur: WetDry
    fu: float = 0.0
    lift: float = 0.15
    albedo: np.ndarray = field(default=None)  # (h, w, 3) linear, or (3,) uniform
    tangent_map: np.ndarray | None = None
    wetness_map: np.ndarray | None = None
    drying_map: np.ndarray | None = None
    name: str = "default"


@functools.cache
def _breed(name: str) -> np.ndarray:
    return breed_albedo(name, ATLAS_SIZE)


@functools.cache
def _height_map() -> np.ndarray:
    return height_wetness_map(ATLAS_SIZE)


def _vec3(v, where):
    a = np.asarray(v, dtype=np.float64) if isinstance(v, (list, tuple)) else None
    if a is None or a.shape != (3,) or not np.isfinite(a).all():
        raise SceneError(f"{where}: expected a list of 3 numbers, got {v!r}")
    return tuple(float(x) for x in a)


def _check_keys(d: dict, section: str, where: str):
    if not isinstance(d, dict):
        raise SceneError(f"{where}: [{section}] must be a table")
    unknown = sorted(set(d) - _KEYS[section])
    if unknown:
        raise SceneError(
            f"{where}: unknown key(s) {unknown} in [{section}]; allowed: {sorted(_KEYS[section])}"
        )


def load_scene(path=None) -> Scene:
    """Parse a scene file (or ``None``: the built-in default)."""
    if path is None:
        return scene_from_dict({}, where="default scene", base=".")
    path = os.fspath(path)
    try:
        with open(path, "rb") as f:
            d = tomllib.load(f)
    except FileNotFoundError:
        raise SceneError(f"{path}: scene file not found") from None
    except tomllib.TOMLDecodeError as e:
        raise SceneError(f"{path}: not valid TOML ({e})") from None
    return scene_from_dict(d, where=path, base=os.path.dirname(os.path.abspath(path)))


def scene_from_dict(d: dict, where: str, base: str) -> Scene:
    unknown = sorted(set(d) - set(_KEYS))
    if unknown:
        raise SceneError(f"{where}: unknown section(s) {unknown}; allowed: {sorted(_KEYS)}")
    m, cam, fur = d.get("mesh", {}), d.get("camera", {}), d.get("fur", {})
    for section, table in (("mesh", m), ("camera", cam), ("fur", fur)):
        _check_keys(table, section, where)
    rel = lambda p: p if os.path.isabs(p) else os.path.join(base, p)  # noqa: E731
    # fur
    if "preset" in fur and "params" in fur:
        raise SceneError(f"{where}: [fur] gives both preset and params; choose one")
    try:
        wd = (
            WetDry.load(rel(fur["params"]))
            if "params" in fur
            else preset(fur.get("preset", "brown_dachshund"))
        )
        # the built-in animal defaults to half wet (the "wet-dog default"); other meshes to dry
        fu_default = 0.5 if "path" not in m else 0.0
        fu = float(check_fu(fur.get("fu", fu_default), where=f"{where}: [fur] fu"))
    except ValueError as e:
        raise SceneError(str(e) if str(e).startswith(where) else f"{where}: [fur] {e}") from None
    lift = float(fur.get("lift", 0.15))
    # camera
    try:
        camera = Camera(
            **{
                k: (_vec3(v, f"{where}: [camera] {k}") if k in ("eye", "target", "up") else v)
                for k, v in cam.items()
            }
        )
    except (TypeError, ValueError) as e:
        raise SceneError(f"{where}: [camera] {e}") from None
    # lights
    lights = []
    for i, L in enumerate(d.get("lights", [])):
        _check_keys(L, "lights", f"{where}: lights[{i}]")
        if "direction" not in L:
            raise SceneError(f"{where}: lights[{i}] needs a direction")
        try:
            lights.append(
                Light(
                    _vec3(L["direction"], f"{where}: lights[{i}].direction"),
                    _vec3(L.get("color", [1, 1, 1]), f"{where}: lights[{i}].color"),
                )
            )
        except ValueError as e:
            raise SceneError(f"{where}: lights[{i}]: {e}") from None
    if "lights" not in d:
        lights = [Light(direction=dd, color=c) for dd, c in _DEFAULT_SCENE_LIGHTS]
    lights = tuple(lights)
    # mesh and textures
    if "path" in m and "builtin" in m:
        raise SceneError(f"{where}: [mesh] gives both path and builtin; choose one")
    maps = {k: m[k] for k in ("albedo", "tangent_map", "wetness_map", "drying_map") if k in m}
    file_maps = [k for k, v in maps.items() if not (v in BREEDS or v == "height")]
    if "path" in m:
        mesh = load_mesh(rel(m["path"]), need_uvs=bool(file_maps) or maps.get("albedo") in BREEDS)
        if "comb" in fur:
            mesh = mesh.with_comb(_vec3(fur["comb"], f"{where}: [fur] comb"))
        elif mesh.combs is None:
            mesh = mesh.with_comb((0.0, -1.0, 0.0))
        builtin = False
    else:
        mesh = builtin_mesh(m.get("builtin", "dachshund"))
        if "comb" in fur:
            mesh = mesh.with_comb(_vec3(fur["comb"], f"{where}: [fur] comb"))
        builtin = True
    default_texture = (
        PRESET_TEXTURE.get(fur.get("preset", "brown_dachshund"), "brown_dachshund")
        if builtin
        else None
    )
    albedo_spec = maps.get("albedo", default_texture)
    if albedo_spec is None:
        albedo = np.asarray(PRESET_ALBEDO.get(fur.get("preset", ""), (0.35, 0.2, 0.09)), np.float32)
    elif albedo_spec in BREEDS:
        if not builtin:
            raise SceneError(
                f"{where}: [mesh] albedo = {albedo_spec!r} is a built-in breed texture; it fits only the built-in mesh"
            )
        albedo = _breed(albedo_spec)
    else:
        albedo = load_image(rel(albedo_spec), colour=True, where=f"{where}: [mesh] albedo")

    def data_map(key):
        v = maps.get(key)
        if v is None:
            return None
        if v == "height":
            if not builtin:
                raise SceneError(
                    f"{where}: [mesh] {key} = 'height' needs the built-in mesh; give an image"
                )
            return _height_map()
        img = load_image(rel(v), colour=False, where=f"{where}: [mesh] {key}")
        return img if key == "tangent_map" else img.mean(-1)

    tangent_map = data_map("tangent_map")
    if tangent_map is not None and np.linalg.norm(2 * tangent_map - 1, axis=-1).max() < 0.02:
        raise SceneError(
            f"{where}: [mesh] tangent_map decodes to zero everywhere (mid-grey); see SPEC 4"
        )
    wetness = data_map("wetness_map")
    if "wetness_map" not in maps and builtin:
        wetness = _height_map()
    return Scene(
        mesh=mesh,
        camera=camera,
        lights=lights,
        fur=wd,
        fu=fu,
        lift=lift,
        albedo=albedo,
        tangent_map=tangent_map,
        wetness_map=wetness,
        drying_map=data_map("drying_map"),
        name=where,
    )
