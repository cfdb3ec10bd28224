"""Budget checks before work starts: image pixel limits derived from the work asked, SSAA
samples against the OpenGL maximum texture size, and an estimate of the memory needed
against the memory available. Each refusal is a ``BudgetError`` that says what to lower.

Limits (README, "Bad input"):

- a texture or map may have up to ``max(4096², 4 x the samples rendered)`` pixels, and at
  most the GL maximum texture size a side; a photograph up to 8192² pixels; a fit target
  or mask exactly the scene's size. ``--max-pixels N`` or ``JAXFUR_MAX_PIXELS=N`` raises
  the pixel limits.
- ``width x ssaa`` and ``height x ssaa`` at most the GL maximum texture size (the
  G-buffer pass always runs on GL; llvmpipe: 16384).
- the estimated memory at most 90 % of the memory available now (``MemAvailable`` and the
  cgroup limit); ``JAXFUR_MAX_MEMORY`` (bytes, or with K/M/G) replaces that allowance.
"""

from __future__ import annotations

import os

from ._errors import BudgetError, InputError
from ._input import PixelLimit

TEXTURE_PIXELS = 4096 * 4096
PHOTO_PIXELS = 8192 * 8192
LLVMPIPE_MAX_TEXTURE = 16384  # Mesa llvmpipe's GL_MAX_TEXTURE_SIZE
ENV_MAX_PIXELS = "JAXFUR_MAX_PIXELS"
ENV_MAX_MEMORY = "JAXFUR_MAX_MEMORY"

# Memory model, from peak RSS of `jaxfur render` / `jaxfur fit` on the CI machine (JAX 0.10
# CPU, Mesa llvmpipe): ~0.4 GB for a tiny render; per SSAA sample of a render on either
# backend (G-buffer targets, read-back planes, XLA temporaries) 150 bytes at 0.8 M samples,
# 205 at 12.6 M, 246 at 33.5 M (8.7 GB): 320 leaves a margin for the growth; a fit holds
# ~2.2 kB per target pixel with 13 unknowns (its Jacobian: ~150 bytes per unknown).
BASE_BYTES = 512 * 2**20
SAMPLE_BYTES = 320
FIT_UNKNOWN_BYTES = 160
_ALLOWANCE = 0.9
_WHY = "; raise it with --max-pixels N (or JAXFUR_MAX_PIXELS)"


def max_pixels_override(option: int | None = None) -> int | None:
    """The pixel limit the user asked for: the option, else ``JAXFUR_MAX_PIXELS``, else None."""
    if option is not None:
        if option < 1:
            raise InputError(f"--max-pixels {option}: expected a positive number of pixels")
        return int(option)
    env = os.environ.get(ENV_MAX_PIXELS)
    if env is None or env == "":
        return None
    try:
        value = int(env)
    except ValueError:
        value = 0
    if value < 1:
        raise InputError(f"{ENV_MAX_PIXELS}={env!r}: expected a positive number of pixels")
    return value


def texture_limit(samples: int, override: int | None = None, side: int | None = None) -> PixelLimit:
    """The largest texture or map for a render of ``samples`` SSAA samples:
    ``max(4096², 4 samples)`` pixels (or ``override``), at most ``side`` a side."""
    if override is not None:
        return PixelLimit(override, side, " (--max-pixels / JAXFUR_MAX_PIXELS)")
    pixels = max(TEXTURE_PIXELS, 4 * samples)
    return PixelLimit(
        pixels, side, f" for a texture of this render (4096², or 4x its samples){_WHY}"
    )


def photo_limit(override: int | None = None) -> PixelLimit:
    """The largest photograph ``calibrate`` reads: 8192² pixels, or ``override``."""
    if override is not None:
        return PixelLimit(override, None, " (--max-pixels / JAXFUR_MAX_PIXELS)")
    return PixelLimit(PHOTO_PIXELS, None, f" for a photograph (8192²){_WHY}")


def _cgroup_room() -> int | None:
    try:
        with open("/sys/fs/cgroup/memory.max") as f:
            limit = f.read().strip()
        if limit == "max":
            return None
        with open("/sys/fs/cgroup/memory.current") as f:
            used = int(f.read().strip())
        return max(int(limit) - used, 0)
    except (OSError, ValueError):
        return None


def available_memory() -> int | None:
    """Bytes of memory available now (Linux ``MemAvailable``, capped by the cgroup limit),
    or ``None`` where it cannot be read."""
    room = None
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    room = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError, IndexError):
        room = None
    cg = _cgroup_room()
    if cg is not None:
        room = cg if room is None else min(room, cg)
    return room


def _parse_bytes(text: str) -> int:
    units = {"K": 2**10, "M": 2**20, "G": 2**30, "T": 2**40}
    t = text.strip().upper().removesuffix("B")
    scale = units.get(t[-1:], 1)
    t = t[:-1] if t[-1:] in units else t
    value = float(t) * scale
    if not value > 0:
        raise ValueError
    return int(value)


def memory_allowance() -> tuple[int | None, str]:
    """``(bytes, where it comes from)``: ``JAXFUR_MAX_MEMORY``, else 90 % of what is available."""
    env = os.environ.get(ENV_MAX_MEMORY)
    if env:
        try:
            return _parse_bytes(env), ENV_MAX_MEMORY
        except (ValueError, IndexError):
            raise InputError(
                f"{ENV_MAX_MEMORY}={env!r}: expected bytes, optionally with K, M or G (e.g. 8G)"
            ) from None
    room = available_memory()
    if room is None:
        return None, "unknown"
    return int(_ALLOWANCE * room), "90 % of the memory available"


def _gb(n: int) -> str:
    return f"{n / 2**30:.1f} GB"


def check_memory(need: int, what: str, lower: str) -> None:
    """Refuse work estimated to need ``need`` bytes when the allowance is smaller.

    Arguments
    ---------
    need: the estimate (``render_bytes``, ``fit_bytes``).
    what: the work, for the message (``"render 8192x8192, ssaa 1"``).
    lower: what the user can lower (``"--width/--height, --ssaa or --strip"``).
    """
    allowed, source = memory_allowance()
    if allowed is not None and need > allowed:
        raise BudgetError(
            f"{what} needs about {_gb(need)} of memory, more than the {_gb(allowed)} allowed "
            f"({source}); lower {lower}, or set {ENV_MAX_MEMORY}"
        )


def check_samples(width: int, height: int, ssaa: int, max_texture: int, lower: str) -> None:
    """Refuse ``width x ssaa`` or ``height x ssaa`` above the GL maximum texture size."""
    big = max(width, height) * ssaa
    if big > max_texture:
        raise BudgetError(
            f"{width}x{height} at --ssaa {ssaa} is {width * ssaa}x{height * ssaa} samples; the "
            f"OpenGL maximum texture size here is {max_texture} a side; lower {lower}"
        )


def render_bytes(samples: int, out_pixels: int = 0, held_bytes: int = 0) -> int:
    """Estimated peak memory of rendering one image of ``samples`` SSAA samples, plus the
    ``out_pixels`` of float output held (3 x 4 bytes each) and ``held_bytes`` of anything else."""
    return BASE_BYTES + SAMPLE_BYTES * samples + 12 * out_pixels + held_bytes


def fit_bytes(pixels: int, targets: int, unknowns: int, fits: int = 1) -> int:
    """Estimated peak memory of a fit: ``pixels`` per target, ``targets`` targets per fit,
    ``unknowns`` unknowns, ``fits`` fits solved together."""
    return BASE_BYTES + fits * targets * pixels * (SAMPLE_BYTES + FIT_UNKNOWN_BYTES * unknowns)
