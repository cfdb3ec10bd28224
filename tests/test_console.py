"""The ``jaxfur`` executable's entry point (``jaxfur._console``): one OpenBLAS thread, set
before NumPy is imported, where the user chose no number."""

import gc
import os
import subprocess
import sys
from importlib import metadata

import pytest

from jaxfur import _console
from jaxfur.cli import _main, _startup


def _python(code: str, **env) -> str:
    environ = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    environ.update(env)
    out = subprocess.run([sys.executable, "-c", code], env=environ, capture_output=True,
                         text=True, check=True)  # fmt: skip
    return out.stdout.strip()


_THREADS = "len(os.listdir('/proc/self/task'))"


def test_the_executable_is_the_console_entry():
    (entry,) = metadata.entry_points(group="console_scripts", name="jaxfur")
    assert entry.value == "jaxfur._console:console"


def test_importing_the_entry_imports_no_numpy():
    assert _python("import sys, jaxfur._console; print('numpy' in sys.modules)") == "False"


@pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="counts threads in /proc")
def test_one_blas_thread_before_numpy_leaves_numpy_one_thread():
    """Set before NumPy's import, NumPy starts no BLAS thread (the process keeps its one
    thread); the value is 1."""
    code = (
        "import os, jaxfur._console as c; c.one_blas_thread(); import numpy; "
        f"print(os.environ['OPENBLAS_NUM_THREADS'], {_THREADS})"
    )
    assert _python(code) == "1 1"


def test_one_blas_thread_keeps_the_users_number_and_comes_too_late_after_numpy():
    code = (
        "import os, jaxfur._console as c; c.one_blas_thread(); "
        "print(os.environ['OPENBLAS_NUM_THREADS'])"
    )
    assert _python(code, OPENBLAS_NUM_THREADS="2") == "2"
    late = (
        "import os, numpy, jaxfur._console as c; c.one_blas_thread(); "
        "print(os.environ.get('OPENBLAS_NUM_THREADS'))"
    )
    assert _python(late) == "None"


def test_console_holds_the_collector_and_runs_the_command_line(monkeypatch):
    seen = {}
    monkeypatch.setattr(_console, "one_blas_thread", lambda: seen.setdefault("blas", True))

    def console():
        seen["held"] = not gc.isenabled()
        raise SystemExit(0)

    monkeypatch.setattr(_main, "console", console)
    was = gc.isenabled()
    gc.enable()
    try:
        with pytest.raises(SystemExit):
            _console.console()
    finally:
        (gc.enable if was else gc.disable)()
        _startup._held = False
    assert seen == {"blas": True, "held": True}
