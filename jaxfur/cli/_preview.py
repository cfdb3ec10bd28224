"""``jaxfur preview``: the interactive window, or headless frames for fps measurements.

Keys: Up/Down wetness +-0.05, D drying on/off, Left/Right orbit, P next preset,
S screenshot (linear image to preview-NNN.png), Esc/Q quit. The title shows fps.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import time

import numpy as np

from ..model._presets import PRESETS, preset
from ..scene._file import Scene
from ._interrupt import check_interrupt


def _orbit(camera, angle: float):
    eye, target = np.asarray(camera.eye), np.asarray(camera.target)
    d = eye - target
    c, s = math.cos(angle), math.sin(angle)
    d = np.array([c * d[0] + s * d[2], d[1], -s * d[0] + c * d[2]])
    return dataclasses.replace(camera, eye=tuple(float(x) for x in target + d))


PATHS = ("forward", "gbuffer")  # ForwardRenderer (the default), RealtimeRenderer


def _renderer(path: str):
    """The renderer class of ``path``, culling the back faces of a closed mesh
    (``cull=True``: only where that cannot uncover anything, ``BackFaceCulling``)."""
    if path not in PATHS:
        raise ValueError(f"preview path {path!r}; allowed: {', '.join(PATHS)}")
    from ..gl._forward import ForwardRenderer
    from ..gl._realtime import RealtimeRenderer

    return functools.partial(ForwardRenderer if path == "forward" else RealtimeRenderer, cull=True)


def offscreen_fps(
    scene: Scene, frames: int, ssaa: int = 1, drying: bool = False, path: str = "forward"
) -> float:
    """Render ``frames`` frames headless (wetness sweeping 0 -> 1), return frames per second
    (render only: no read-back; the first frame, which compiles, is not counted). ``path``:
    ``"forward"`` (one shading pass over the mesh) or ``"gbuffer"`` (G-buffer, shading)."""
    with _renderer(path)(scene, ssaa=ssaa, drying=drying) as r:
        r.draw()
        r.ctx.finish()
        t0 = time.perf_counter()
        for i in range(frames):
            r.set_fu(i / max(frames - 1, 1))
            r.draw()
            check_interrupt()  # a safe point: between frames
        r.ctx.finish()
        return frames / (time.perf_counter() - t0)


def _screenshot(r, camera, n: int) -> int:
    """The current view, drawn offscreen (already sRGB-encoded: the renderer has srgb=True),
    to the first ``preview-NNN.png`` from ``n`` on that does not exist; returns its number."""
    from ..io._output import write_image

    while os.path.lexists(f"preview-{n:03d}.png"):
        n += 1
    r.draw(camera)
    enc = r.read()
    img = np.round(np.clip(enc, 0, 1).transpose(1, 2, 0) * 255).astype(np.uint8)
    write_image(f"preview-{n:03d}.png", img)
    print(f"wrote preview-{n:03d}.png")
    return n


def run_window(
    scene: Scene,
    ssaa: int = 1,
    drying: bool = False,
    max_frames: int | None = None,
    path: str = "forward",
    *,
    window,
) -> float:
    """The interactive window; returns the mean fps. ``max_frames`` ends it after N frames;
    ``path`` as for ``offscreen_fps``; ``window``: a ``gl._context.window_context`` result,
    sized to the camera and shown here; the caller closes it (``close_window``)."""
    renderer = _renderer(path)

    scene = dataclasses.replace(scene)  # P swaps presets on this copy, not the caller's
    cam = scene.camera
    glfw, window, ctx = window
    glfw.set_window_size(window, cam.width, cam.height)
    glfw.show_window(window)
    ctx.screen.viewport = (0, 0, *glfw.get_framebuffer_size(window))
    state = {
        "fu": scene.fu,
        "drying": drying,
        "preset": 0,
        "orbit": 0.0,
        "shot": 0,
        "rebuild": False,
    }
    names = list(PRESETS)

    def build():
        return renderer(scene, ssaa=ssaa, drying=state["drying"], srgb=True, ctx=ctx)

    r = None

    def on_key(_w, key, _sc, action, _mods):
        if action not in (glfw.PRESS, glfw.REPEAT):
            return
        if key in (glfw.KEY_ESCAPE, glfw.KEY_Q):
            glfw.set_window_should_close(window, True)
        elif key in (glfw.KEY_UP, glfw.KEY_DOWN):
            state["fu"] = min(1.0, max(0.0, state["fu"] + (0.05 if key == glfw.KEY_UP else -0.05)))
        elif key in (glfw.KEY_LEFT, glfw.KEY_RIGHT):
            state["orbit"] += 0.1 if key == glfw.KEY_RIGHT else -0.1
        elif key == glfw.KEY_D:
            state["drying"], state["rebuild"] = not state["drying"], True
        elif key == glfw.KEY_P:
            state["preset"] = (state["preset"] + 1) % len(names)
            scene.fur, state["rebuild"] = preset(names[state["preset"]]), True
        elif key == glfw.KEY_S:
            state["shot"] = _screenshot(r, _orbit(cam, state["orbit"]), state["shot"] + 1)

    glfw.set_key_callback(window, on_key)
    frames = 0
    try:
        r = build()
        t0 = last = time.perf_counter()
        while not glfw.window_should_close(window):
            if state["rebuild"]:
                r.release()
                r, state["rebuild"] = build(), False
            r.set_fu(state["fu"])
            r.draw(_orbit(cam, state["orbit"]), target=ctx.screen)
            glfw.swap_buffers(window)
            glfw.poll_events()
            frames += 1
            now = time.perf_counter()
            if now - last > 0.5:
                fps = frames / (now - t0)
                glfw.set_window_title(
                    window,
                    f"jaxfur  fu={state['fu']:.2f}{' drying' if state['drying'] else ''}  "
                    f"{names[state['preset']]}  {fps:.1f} fps",
                )
                last = now
            check_interrupt()  # a safe point: between frames
            if max_frames is not None and frames >= max_frames:
                break
        return frames / (time.perf_counter() - t0)
    finally:
        if r is not None:
            r.release()
