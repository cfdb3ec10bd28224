"""Scene files (TOML): mesh, textures, camera, lights and fur, with defaults for everything.

    [mesh]      path = "dog.obj" | builtin = "dachshund"; albedo = "dalmatian" | "fur.png";
                tangent_map = "t.png" | "flow" | "combs"; wetness_map = "w.png" | "rain" | "height";
                drying_map = "d.png" | "sun"; sun = [x, y, z];
                skin = "skin.png" | [r, g, b] (linear; default: the albedo);
                two_sided = true (an open mesh; closed meshes are shaded one-sided);
                cast_shadows = true (the body shadows its fur from each light, at most 4)
    [camera]    eye, target, up, fov_y, width, height (a mesh file without eye and target:
                fitted to its bounds)
    [[lights]]  direction, color
    [fur]       preset = "tiger" | params = "fits/x/params.json"; fu; comb; lift
                (a fit's params.json also carries its colour factors: they multiply
                the albedo, the skin colour and the light colours, ``_factors``)

Every key has a type and a range (``SCENE_KEYS``, a typed key table: a new key is one
entry); relative paths are relative to the scene file. An unknown section or key, a value
of the wrong type (``width = true``, ``width = 64.5``, ``width = "64"``), a non-finite or
out-of-range value is an error naming the file, the key and what is allowed. An empty (or
absent) scene is the built-in wet-dog default. Every file is read through ``jaxfur.io``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from ..io._budget import LLVMPIPE_MAX_TEXTURE, texture_limit
from ..io._input import read_toml
from ..io._keys import Bool, Float, Int, OneOf, Path, Str, Vec, check_table, show
from ..model._cast_shadow import MAX_SHADOW_LIGHTS
from ..model._gbuffer import Light
from ..model._params import WetDry
from ..model._presets import PRESET_ALBEDO, PRESETS
from ..model._presets import preset as preset_params
from ..model._tangents import DEFAULT_LIFT, TANGENT_MAP_MIN_LENGTH
from ._builtin import (
    BUILTIN_TANGENT_MAP,
    BUILTIN_WETNESS_MAP,
    COMBED_TANGENTS,
    DEFAULT_FUR_PRESET,
    DEFAULT_SUN,
    DRYING_MAPS,
    WETNESS_MAPS,
    atlas_placeholder,
    builtin_albedo,
    builtin_mesh,
    builtin_tangent_map,
    preset_texture,
    vertex_map,
)
from ._camera import Camera
from ._errors import SceneError
from ._factors import ColourFactors, apply_factors
from ._framing import clip_planes, fit_camera
from ._images import load_image
from ._maps import BREEDS
from ._mesh import Mesh, load_mesh
from ._params_file import load_fit_params

CAMERA_MAX_SIDE = 8192  # Camera's own limit (scene/_camera.py)
LIFT_MAX = 10.0  # lift = 10: hairs 84 degrees off the skin; beyond, numerically standing up
LIGHT_MAX = 1e4  # a light colour component (linear RGB intensity)


SCENE_KEYS = {
    "mesh": {
        "path": Path("a mesh file name (.obj, .ply, .stl, .off)"),
        "builtin": Str(("dachshund",)),
        "albedo": Path("an sRGB image file name", names=BREEDS),
        "tangent_map": Path("an image file name", names=(BUILTIN_TANGENT_MAP, COMBED_TANGENTS)),
        "wetness_map": Path("a grey image file name", names=WETNESS_MAPS),
        "drying_map": Path("a grey image file name", names=DRYING_MAPS),
        "sun": Vec(3, nonzero=True),  # toward the sun, for drying_map = "sun"
        # the skin's colour (SPEC 3, 3.16): an sRGB image in the mesh's UVs or linear RGB
        "skin": OneOf((Vec(3, 0.0, 1.0), Path("an sRGB image file name"))),
        "two_sided": Bool(),  # an open mesh: shade both sides (SPEC 4), default false
        # the mesh shadows itself from every light (docs/model.md, "Cast shadows")
        "cast_shadows": Bool(),
    },
    "camera": {
        "eye": Vec(3),
        "target": Vec(3),
        "up": Vec(3, nonzero=True),
        "fov_y": Float(0.0, 180.0, lo_open=True, hi_open=True),
        "width": Int(1, CAMERA_MAX_SIDE),
        "height": Int(1, CAMERA_MAX_SIDE),
    },
    "lights": {"direction": Vec(3, nonzero=True), "color": Vec(3, 0.0, LIGHT_MAX)},
    "fur": {
        "preset": Str(tuple(PRESETS)),
        "params": Path("a parameter JSON file name"),
        "fu": Float(0.0, 1.0),
        "comb": Vec(3),
        "lift": Float(0.0, LIFT_MAX),
    },
}
_MAPS = ("albedo", "tangent_map", "wetness_map", "drying_map")
# (direction toward the light, colour) of the default scene; Light objects per call.
_DEFAULT_SCENE_LIGHTS = (
    ((0.4, 0.8, 0.6), (1.0, 0.96, 0.9)),
    ((-0.8, 0.3, -0.5), (0.35, 0.38, 0.45)),
)


@dataclass
class Scene:
    """Everything a render needs: what ``load_scene`` returns and both backends draw.

    Arguments
    ---------
    mesh, camera, lights
        The ``Mesh``, the ``Camera`` and the ``Light`` tuple.
    fur
        The ``WetDry`` parameters; ``fu`` the global wetness in [0, 1] (3.20).
    lift
        How far hairs stand off the skin: ``T = normalize(T_plane + lift N)`` (SPEC 4).
    albedo
        ``(h, w, 3)`` linear texture (sampled by the mesh's UVs) or ``(3,)`` uniform colour.
    skin
        The skin's colour, as ``albedo``, or ``None``: the albedo (SPEC 3, 3.16).
    tangent_map
        ``(h, w, 3)`` dynamic tangent map in [0, 1] (SPEC 4), or ``None``.
    wetness_map, drying_map
        ``(h, w)`` images or ``(n,)`` per-vertex values in [0, 1] (SPEC 5.2), or ``None``.
    name
        How reports name the scene.
    two_sided
        Shade back faces too (open meshes); closed meshes are one-sided (SPEC 4, rev. 2).
    cast_shadows
        The mesh casts shadows on itself from every light (shadow maps; the G-buffer's
        ``visibility``, docs/model.md). Off by default (the thesis' model has none).
    """

    mesh: Mesh
    camera: Camera
    lights: tuple[Light, ...]
    fur: WetDry
    fu: float = 0.0
    lift: float = DEFAULT_LIFT
    albedo: np.ndarray = field(default=None)  # (h, w, 3) linear, or (3,) uniform
    skin: np.ndarray | None = None  # as albedo; None: the skin is the albedo (SPEC 3)
    tangent_map: np.ndarray | None = None
    wetness_map: np.ndarray | None = None
    drying_map: np.ndarray | None = None
    name: str = "default"
    two_sided: bool = False  # SPEC 4: closed meshes one-sided; True flips N toward the eye
    cast_shadows: bool = False  # the mesh shadows itself (GBuffer.visibility)


def load_scene(
    path=None,
    *,
    width: int | None = None,
    height: int | None = None,
    ssaa: int = 1,
    max_pixels: int | None = None,
    max_side: int = LLVMPIPE_MAX_TEXTURE,
    preset: str | None = None,
    fur: tuple[WetDry, ColourFactors | None] | None = None,
    bake: bool = True,
) -> Scene:
    """Parse a scene file (or ``None``: the built-in default).

    Arguments
    ---------
    path: the TOML file, or ``None``.
    width, height: override the camera's size (the command line's ``--width/--height``).
    ssaa: samples per pixel axis the scene is rendered with (for the texture limit).
    max_pixels: the largest texture or map in pixels (default: ``io.texture_limit``,
        ``max(4096², 4 x the samples rendered)``).
    max_side: the largest texture side (the GL maximum texture size).
    preset: a preset name that replaces the file's ``[fur] preset`` or ``params`` (the
        command line's ``--preset``); the built-in mesh then wears its breed texture too,
        unless the file names an ``albedo``.
    fur: ``(params, factors)`` that replace the file's ``[fur] preset`` or ``params`` and
        the colour factors of its params file (the command line's ``--params``, or a fit's
        start: ``load_fit_params``); the textures stay the file's. Not with ``preset``.
    bake: ``False`` leaves the built-in mesh's atlas textures and the named per-vertex maps
        unbaked: placeholders of their shapes stand in for them (``atlas_placeholder``,
        zeros per vertex). The scene has the same camera,
        lights, fur and layout (which maps it has: ``render.placeholder_gbuffer``), for
        planning a program before the slow part is made; everything else is read and
        checked as usual.

    Returns
    -------
    The ``Scene``. Raises ``SceneError`` (an ``InputError``) naming the file and the key.
    """
    if path is None:
        d, where, base = {}, "default scene", "."
    else:
        path = os.fspath(path)
        d, where = read_toml(path, "scene file"), path
        base = os.path.dirname(os.path.abspath(path))
    return scene_from_dict(
        d,
        where,
        base,
        width=width,
        height=height,
        ssaa=ssaa,
        max_pixels=max_pixels,
        max_side=max_side,
        preset=preset,
        fur=fur,
        bake=bake,
    )


def _camera(cam: dict, where: str, width, height, mesh: Mesh, fit: bool) -> Camera:
    """The scene's camera; with ``fit`` (a mesh file) and neither ``eye`` nor ``target``
    given, one fitted to the mesh's bounds (``_framing.fit_camera``). Its clip planes
    always hold the mesh (``_framing.clip_planes``)."""
    if width is not None:
        cam["width"] = width
    if height is not None:
        cam["height"] = height
    try:
        if fit and "eye" not in cam and "target" not in cam:
            base = Camera()
            camera = fit_camera(
                mesh.positions,
                width=cam.get("width", base.width),
                height=cam.get("height", base.height),
                fov_y=cam.get("fov_y", base.fov_y),
                up=cam.get("up", base.up),
            )
        else:
            camera = Camera(**cam)
        return clip_planes(camera, mesh.positions)
    except ValueError as e:
        raise SceneError(f"{where}: [camera] {e}") from None


def _lights(d: dict, where: str) -> tuple[Light, ...]:
    if "lights" not in d:
        return tuple(Light(direction=dd, color=c) for dd, c in _DEFAULT_SCENE_LIGHTS)
    table = d["lights"]
    if not isinstance(table, list) or not all(isinstance(x, dict) for x in table):
        raise SceneError(f"{where}: lights = {show(table)}: expected [[lights]] tables")
    lights = []
    for i, L in enumerate(table):
        v = check_table(L, SCENE_KEYS["lights"], f"{where}: lights[{i}]", sep=".")
        if "direction" not in v:
            raise SceneError(f"{where}: lights[{i}] needs a direction")
        lights.append(Light(v["direction"], v.get("color", (1.0, 1.0, 1.0))))
    return tuple(lights)


def scene_from_dict(
    d: dict,
    where: str,
    base: str,
    *,
    width=None,
    height=None,
    ssaa: int = 1,
    max_pixels=None,
    max_side=LLVMPIPE_MAX_TEXTURE,
    preset: str | None = None,
    fur: tuple[WetDry, ColourFactors | None] | None = None,
    bake: bool = True,
) -> Scene:
    """A scene from a parsed TOML dict (``load_scene`` without the file); same arguments."""
    unknown = sorted(set(d) - set(SCENE_KEYS))
    if unknown:
        raise SceneError(
            f"{where}: unknown section(s) {', '.join(unknown)}; "
            f"allowed: {', '.join(sorted(SCENE_KEYS))}"
        )
    if preset is not None and fur is not None:
        raise ValueError("scene_from_dict: give preset or fur, not both")
    override = fur  # the argument; from here on, fur is the file's [fur] table
    m, cam, fur = (
        check_table(d.get(s, {}), SCENE_KEYS[s], f"{where}: [{s}]")
        for s in ("mesh", "camera", "fur")
    )
    rel = lambda p: p if os.path.isabs(p) else os.path.join(base, p)  # noqa: E731
    # fur: the override (the command line's --preset) replaces the file's preset or params
    if "preset" in fur and "params" in fur:
        raise SceneError(f"{where}: [fur] gives both preset and params; choose one")
    factors = None
    if preset is not None:
        if preset not in PRESETS:
            raise SceneError(f"preset {preset!r}: unknown; known presets: {', '.join(PRESETS)}")
        preset_name = preset
        wd = preset_params(preset_name)
    elif "params" in fur:
        preset_name = None
        wd, factors = load_fit_params(rel(fur["params"]), f"{where}: [fur] params")
    else:
        preset_name = fur.get("preset", DEFAULT_FUR_PRESET)
        wd = preset_params(preset_name)
    if override is not None:  # the fur and factors of --params, or of a fit's start
        wd, factors = override
    # the built-in animal defaults to half wet (the "wet-dog default"); other meshes to dry
    fu = fur.get("fu", 0.5 if "path" not in m else 0.0)
    lights = _lights(d, where)
    if m.get("cast_shadows", False) and len(lights) > MAX_SHADOW_LIGHTS:
        raise SceneError(
            f"{where}: [mesh] cast_shadows = true with {len(lights)} lights; the GL passes "
            f"shadow at most {MAX_SHADOW_LIGHTS} lights"
        )
    if factors is not None:  # one light factor per light: checked before the mesh is read
        try:
            factors.light_factors(len(lights))
        except ValueError as e:
            raise SceneError(f"{where}: {e}") from None
    # mesh and textures
    if "path" in m and "builtin" in m:
        raise SceneError(f"{where}: [mesh] gives both path and builtin; choose one")
    maps = {k: m[k] for k in _MAPS if k in m}
    if isinstance(m.get("skin"), str):  # a skin image is a map of the mesh's UVs
        maps["skin"] = m["skin"]
    builtin = "path" not in m
    named = {k: v for k, v in maps.items() if v in getattr(SCENE_KEYS["mesh"][k], "names", ())}
    for k in ("albedo", "tangent_map"):  # atlas textures of the built-in mesh
        if k in named and not builtin and named[k] != COMBED_TANGENTS:
            raise SceneError(
                f"{where}: [mesh] {k} = {show(named[k])} is built in for the built-in mesh "
                "only; give an image"
            )
    if "sun" in m and maps.get("drying_map") != "sun":
        raise SceneError(f'{where}: [mesh] sun is for drying_map = "sun"; add it or drop sun')
    if builtin:
        mesh = builtin_mesh(m.get("builtin", "dachshund"))
    else:
        need_uvs = len(maps) > len(named)  # a texture or map from a file
        mesh = load_mesh(rel(m["path"]), need_uvs=need_uvs, what=f"{where}: [mesh] path")
        if mesh.combs is None and "comb" not in fur:
            mesh = mesh.with_comb((0.0, -1.0, 0.0))
    if "comb" in fur:
        mesh = mesh.with_comb(fur["comb"])
    camera = _camera(cam, where, width, height, mesh, fit=not builtin)
    limit = texture_limit(camera.width * camera.height * ssaa * ssaa, max_pixels, max_side)

    def image(key, colour):
        names = getattr(SCENE_KEYS["mesh"].get(key), "names", ())
        what = f"{where}: [mesh] {key}" + (
            f" (a file, or one of: {', '.join(names)})" if names else ""
        )
        return load_image(rel(maps[key]), colour=colour, where=what, limit=limit)

    texture_name = preset_texture(preset_name)
    if "albedo" in maps and "albedo" not in named:
        albedo = image("albedo", colour=True)
    elif builtin:  # a breed texture: the one named, or the preset's
        breed = maps.get("albedo", texture_name)
        albedo = builtin_albedo(breed) if bake else atlas_placeholder(breed)
    else:  # a mesh file without a texture: the preset's uniform colour
        albedo = np.asarray(PRESET_ALBEDO.get(preset_name, (0.35, 0.2, 0.09)), np.float32)

    def data_map(key):
        v = maps.get(key)
        if v is None:
            return None
        if key in named:  # per vertex, on any mesh
            if not bake:
                return np.zeros(len(mesh.positions), np.float32)
            return vertex_map(v, mesh, sun=m.get("sun", DEFAULT_SUN))
        return image(key, colour=False).mean(-1)

    # the built-in mesh's defaults: its hair flow (unless [fur] comb) and the rain map
    if builtin and "tangent_map" not in maps and "comb" not in fur:
        maps["tangent_map"] = named["tangent_map"] = BUILTIN_TANGENT_MAP
    if builtin and "wetness_map" not in maps:
        maps["wetness_map"] = named["wetness_map"] = BUILTIN_WETNESS_MAP
    if named.get("tangent_map") == COMBED_TANGENTS:
        tangent_map = None  # the G-buffer pass combs: per-vertex combs and [fur] lift
    elif "tangent_map" in named:
        tangent_map = builtin_tangent_map() if bake else atlas_placeholder()
    elif "tangent_map" in maps:
        tangent_map = image("tangent_map", colour=False)
    else:
        tangent_map = None
    decoded = None if tangent_map is None else np.linalg.norm(2 * tangent_map - 1, axis=-1)
    if decoded is not None and decoded.max() <= TANGENT_MAP_MIN_LENGTH:  # all fall back
        raise SceneError(
            f"{where}: [mesh] tangent_map decodes to zero everywhere (mid-grey); see SPEC 4"
        )
    wetness = data_map("wetness_map")
    if "skin" in maps:
        skin = image("skin", colour=True)
    else:
        skin = None if "skin" not in m else np.asarray(m["skin"], np.float32)
    scene = Scene(
        mesh=mesh,
        camera=camera,
        lights=lights,
        fur=wd,
        fu=fu,
        lift=fur.get("lift", DEFAULT_LIFT),
        albedo=albedo,
        skin=skin,
        tangent_map=tangent_map,
        wetness_map=wetness,
        drying_map=data_map("drying_map"),
        name=where,
        two_sided=m.get("two_sided", False),
        cast_shadows=m.get("cast_shadows", False),
    )
    return apply_factors(scene, factors)
