import os
import select
import shutil
import subprocess
import time

import numpy as np
import pytest
from conftest import small_default_scene

import jaxfur
from jaxfur.cli import main
from jaxfur.gl import RealtimeRenderer
from jaxfur.render import render_scene


@pytest.fixture(scope="module")
def small():
    """The dog at the other tests' 48x36 (tests/render, the fits): the same programs."""
    return small_default_scene(48, 36)


def _realtime(scene, fu, **kw):
    r = RealtimeRenderer(scene, **kw)
    try:
        r.set_fu(fu)
        r.draw()
        return r.read()
    finally:
        r.release()


@pytest.mark.parametrize("ssaa", [1, 2, 4])
def test_realtime_renderer_matches_jax(small, ssaa):
    np.testing.assert_allclose(
        _realtime(small, 0.6, ssaa=ssaa), render_scene(small, "jax", fu=0.6, ssaa=ssaa), atol=1e-4
    )


def test_realtime_drying_uses_the_inverted_wetness_map(small):
    np.testing.assert_allclose(
        _realtime(small, 0.5, drying=True),
        render_scene(small, "jax", fu=0.5, drying=True),
        atol=1e-4,
    )


def test_set_fur_refuses_a_new_structure(small):
    r = RealtimeRenderer(small)
    try:
        r.set_fur(jaxfur.preset("tiger"), 0.2)  # same structure: fine
        with pytest.raises(ValueError, match="another program"):
            r.set_fur(
                jaxfur.preset("dalmatian")
            )  # rho_reflect == rho_transmit: no K in the program
    finally:
        r.release()


def test_preview_offscreen_prints_fps(tmp_path, capsys):
    scene = tmp_path / "s.toml"
    scene.write_text("[camera]\nwidth = 64\nheight = 48\n")
    assert main(["preview", "--scene", str(scene), "--offscreen", "--frames", "5"]) == 0
    out = capsys.readouterr().out.strip().splitlines()[-1]
    assert out.startswith("fps=") and float(out[4:]) > 0


def test_preview_without_display_says_so(monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["preview"]) == 2
    assert "jaxfur render" in capsys.readouterr().err


@pytest.fixture
def xvfb(monkeypatch):
    exe = shutil.which("Xvfb")
    if exe is None:
        if os.environ.get("CI"):
            pytest.fail("Xvfb is not installed; .ci/run installs it for the window test")
        pytest.skip("Xvfb is not installed (apt-get install xvfb) - the window test runs in CI")
    # -displayfd: Xvfb picks a free display number and writes it once it accepts clients
    # (no fixed number that another server may hold, no sleep)
    read_end, write_end = os.pipe()
    proc = subprocess.Popen(
        [exe, "-displayfd", str(write_end), "-screen", "0", "640x480x24"],
        pass_fds=(write_end,),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    os.close(write_end)
    try:
        number = b""
        deadline = time.monotonic() + 30
        while not number.endswith(b"\n") and time.monotonic() < deadline:
            ready, _, _ = select.select([read_end], [], [], 0.5)
            if ready:
                chunk = os.read(read_end, 16)
                if not chunk:
                    break
                number += chunk
    finally:
        os.close(read_end)
    if not number.strip().isdigit():
        proc.kill()
        pytest.fail(f"Xvfb did not start (it wrote {number!r}; exit code {proc.poll()})")
    display = f":{int(number)}"
    monkeypatch.setenv("DISPLAY", display)
    yield display
    proc.terminate()
    proc.wait(timeout=10)


def test_preview_window_under_xvfb(xvfb, tmp_path):
    """In a subprocess: Xlib ends the process that still holds a connection when the X
    server goes away, which must not be the test runner."""
    import sys

    scene = tmp_path / "s.toml"
    scene.write_text("[camera]\nwidth = 64\nheight = 48\n")
    r = subprocess.run(
        [sys.executable, "-m", "jaxfur.cli", "preview", "--scene", str(scene), "--frames", "5"],
        capture_output=True,
        text=True,
        timeout=120,
        env=dict(os.environ, DISPLAY=xvfb),
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip().splitlines()[-1].startswith("fps=")
