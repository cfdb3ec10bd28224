"""Budgets: pixel limits derived from the work, GL sizes, the memory estimate."""

import pytest

from jaxfur.io import (
    BudgetError,
    InputError,
    check_memory,
    check_samples,
    fit_bytes,
    max_pixels_override,
    photo_limit,
    render_bytes,
    texture_limit,
)
from jaxfur.io._budget import BASE_BYTES, SAMPLE_BYTES, _parse_bytes, memory_allowance


def test_texture_limit_from_the_work(monkeypatch):
    assert texture_limit(512 * 384).pixels == 4096 * 4096  # small renders: 4096^2
    assert texture_limit(4096 * 4096).pixels == 4 * 4096 * 4096  # big: 4x the samples
    assert texture_limit(10, override=7, side=16384) == texture_limit(99, 7, 16384)
    assert photo_limit().pixels == 8192 * 8192
    monkeypatch.setenv("JAXFUR_MAX_PIXELS", "123")
    assert max_pixels_override() == 123 and max_pixels_override(5) == 5
    for bad in ("0", "-3", "1e6", "many"):
        monkeypatch.setenv("JAXFUR_MAX_PIXELS", bad)
        with pytest.raises(InputError, match="JAXFUR_MAX_PIXELS"):
            max_pixels_override()
    with pytest.raises(InputError, match="--max-pixels 0"):
        max_pixels_override(0)


def test_samples_against_the_gl_size():
    check_samples(2048, 1024, 8, 16384, "--ssaa")  # 16384 exactly: fine
    with pytest.raises(BudgetError, match="2049x8 at --ssaa 8 is 16392x64 samples.*lower --ssaa"):
        check_samples(2049, 8, 8, 16384, "--ssaa")


def test_memory(monkeypatch):
    # by hand: the base, the samples, 12 bytes per float RGB output pixel
    assert render_bytes(1000, 10, 5) == BASE_BYTES + SAMPLE_BYTES * 1000 + 120 + 5
    assert fit_bytes(100, 2, 3, fits=4) == BASE_BYTES + 4 * 2 * 100 * (SAMPLE_BYTES + 480)
    assert _parse_bytes("8G") == 8 * 2**30 and _parse_bytes("512MB") == 512 * 2**20
    assert _parse_bytes("1000") == 1000
    monkeypatch.setenv("JAXFUR_MAX_MEMORY", "1G")
    assert memory_allowance() == (2**30, "JAXFUR_MAX_MEMORY")
    check_memory(2**30, "render", "--width")
    with pytest.raises(BudgetError) as e:
        check_memory(2**30 + 1, "render 10x10 at --ssaa 1", "--width")
    assert str(e.value) == (
        "render 10x10 at --ssaa 1 needs about 1.0 GB of memory, more than the 1.0 GB allowed "
        "(JAXFUR_MAX_MEMORY); lower --width, or set JAXFUR_MAX_MEMORY"
    )
    monkeypatch.setenv("JAXFUR_MAX_MEMORY", "lots")
    with pytest.raises(InputError, match="JAXFUR_MAX_MEMORY='lots'"):
        check_memory(1, "x", "y")
    monkeypatch.delenv("JAXFUR_MAX_MEMORY")
    allowed, source = memory_allowance()
    assert source.startswith("90 %") and 0 < allowed  # this machine's MemAvailable
