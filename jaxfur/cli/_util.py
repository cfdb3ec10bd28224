"""What the command-line modules share: the usage error, one-line argument errors, the
progress bar, and the checks every command makes before work (GL size, memory)."""

from __future__ import annotations

import argparse
import sys
import time

from ..io._errors import InputError


class UsageError(InputError):
    """Bad input on the command line: printed as one line, exit code 2."""


class ArgumentParser(argparse.ArgumentParser):
    """argparse with one-line errors (``jaxfur render: error: ...``) raised as
    ``UsageError``, so ``main`` reports them like every other bad input."""

    def error(self, message: str):
        e = UsageError(f"{message} (see {self.prog} --help)")
        e.prog = self.prog
        raise e


class VersionAction(argparse.Action):
    """``--version``: ``jaxfur <version>`` (the installed package's metadata, read when
    asked: not on every command) on stdout, then exit 0."""

    def __init__(self, option_strings, dest, **kwargs):
        super().__init__(option_strings, dest, nargs=0, help="print the version and exit")

    def __call__(self, parser, namespace, values, option_string=None):
        import jaxfur

        print(f"jaxfur {jaxfur.__version__}")
        parser.exit()


def add_max_pixels(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--max-pixels",
        type=int,
        metavar="N",
        help="largest image read, in pixels (default: textures max(4096^2, 4x the samples "
        "rendered), photographs 8192^2; or JAXFUR_MAX_PIXELS)",
    )


def add_compile_cache(p: argparse.ArgumentParser, also: str = "") -> None:
    """``--no-compile-cache``; ``also``: what else the command keeps there (help text)."""
    p.add_argument(
        "--no-compile-cache",
        action="store_true",
        help="do not use JAX's persistent compilation cache (~/.cache/jaxfur/xla)" + also,
    )


def jax_compile_cache(args) -> bool:
    """JAX's persistent compilation cache in the user's cache folder
    (``$XDG_CACHE_HOME/jaxfur/xla``), every program cached however quick, before anything
    is compiled: the next run of the same command loads its programs instead of compiling
    them. Off with ``--no-compile-cache``, and where the folder cannot be made or written
    (the command runs without it); a cache folder JAX already has (its own
    ``JAX_COMPILATION_CACHE_DIR``, a caller's configuration) is kept. Returns whether the
    cache is on. A command's entry point, not library code: it changes JAX's configuration
    for the process."""
    if getattr(args, "no_compile_cache", False):
        return False
    import jax

    from ..io._cache import kind_folder, user_cache

    if not jax.config.jax_compilation_cache_dir:  # else already chosen
        folder = kind_folder("xla", user_cache())
        if folder is None:  # it cannot be made or written: no cache (JAX would warn each time)
            return False
        jax.config.update("jax_compilation_cache_dir", folder)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return True


def add_asset_cache(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--no-asset-cache",
        action="store_true",
        help="parse mesh files and bake the built-in dog's textures again instead of reading "
        "the arrays kept from an earlier run (~/.cache/jaxfur/mesh, atlas)",
    )


def progress_bar(i: int, n: int, what: str, t0: float, extra: str = "") -> None:
    """``what [#####.....] i/n  extra  1.2s`` on stderr, redrawn in place; a newline at the end."""
    if n > 1:
        from ._interrupt import line_open

        done = int(30 * i / n)
        print(
            f"\r{what} [{'#' * done}{'.' * (30 - done)}] {i}/{n} {extra} "
            f"{time.perf_counter() - t0:.1f}s",
            end="\n" if i == n else "",
            file=sys.stderr,
            flush=True,
        )
        line_open(i != n)  # an interrupt message then starts on a line of its own


def gl_max_texture(ctx=None) -> int:
    """The GL context's largest texture / render-buffer / viewport side (llvmpipe: 16384);
    ``ctx`` defaults to ``gl_context()``."""
    from ..gl._context import gl_context

    info = (ctx or gl_context()).info
    sides = [info.get("GL_MAX_TEXTURE_SIZE"), info.get("GL_MAX_RENDERBUFFER_SIZE")]
    sides += list(info.get("GL_MAX_VIEWPORT_DIMS") or ())
    return min(int(s) for s in sides if s)


def check_size(value, flag: str, hi: int = 8192) -> None:
    if value is not None and not (1 <= value <= hi):
        raise UsageError(f"{flag} {value}: expected 1 to {hi} pixels")


def check_fu(value, flag: str = "--fu") -> None:
    import math

    if value is not None and not (math.isfinite(value) and 0.0 <= value <= 1.0):
        raise UsageError(f"{flag} {value}: outside [0, 1] (0 = dry, 1 = fully wet)")


def check_preset(name) -> None:
    from ..model._presets import PRESETS

    if name is not None and name not in PRESETS:
        raise UsageError(f"--preset {name!r}: unknown preset; known presets: {', '.join(PRESETS)}")
