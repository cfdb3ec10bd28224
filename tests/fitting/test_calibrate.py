import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxfur
from jaxfur.fitting import calibrate
from jaxfur.model import linear_to_lab, srgb_to_lab


# Published sRGB (D65) -> CIE L*a*b* values (Bruce Lindbloom's calculator; the CIE formulas)
@pytest.mark.parametrize(
    "rgb,lab",
    [
        ((1.0, 1.0, 1.0), (100.0, 0.0, 0.0)),
        ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
        ((1.0, 0.0, 0.0), (53.2408, 80.0925, 67.2032)),
        ((0.0, 1.0, 0.0), (87.7347, -86.1827, 83.1793)),
        ((0.0, 0.0, 1.0), (32.2970, 79.1875, -107.8602)),
    ],
)
def test_lab_reference_values(rgb, lab):
    out = np.asarray(srgb_to_lab(jnp.asarray(rgb, jnp.float64)))
    np.testing.assert_allclose(out, lab, atol=2e-3)


def test_lab_is_differentiable_at_black():
    g = jax.jacfwd(lambda x: linear_to_lab(x))(jnp.zeros(3, jnp.float64))
    assert np.isfinite(np.asarray(g)).all()
    # L* of a dark grey lies on the linear toe: L = 903.3 Y
    assert float(linear_to_lab(jnp.full(3, 1e-4, jnp.float64))[0]) == pytest.approx(
        903.2963 * 1e-4, rel=1e-4
    )


def _lab_inverse_L(L):
    """sRGB-encoded grey with lightness L* (for building test photographs)."""
    Y = ((L + 16) / 116) ** 3 if L > 8 else L / 903.2963
    return float(np.asarray(jaxfur.srgb_encode(jnp.asarray(Y))))


def test_calibration_recovers_the_thesis_percentages():
    """Photos built so that the diffuse patch darkens 30 % in L* and the specular patch
    brightens 30 %: the calibration gives Kd -30 % and Ks +30 %, as Table 4.2."""
    dry = np.zeros((20, 40, 3))
    wet = np.zeros((20, 40, 3))
    dry[:, :20], wet[:, :20] = _lab_inverse_L(60.0), _lab_inverse_L(42.0)  # diffuse patch
    dry[:, 20:], wet[:, 20:] = _lab_inverse_L(20.0), _lab_inverse_L(26.0)  # specular patch
    c = calibrate(dry, wet, boxes=[(0, 0, 20, 20)], spec_boxes=[(20, 0, 40, 20)])
    assert c.delta_diffuse == pytest.approx(0.3, abs=1e-3)
    assert c.delta_specular == pytest.approx(0.3, abs=1e-3)
    assert float(c.params.wet.Kd) == pytest.approx(0.7, abs=1e-3)
    assert float(c.params.wet.Ks) == pytest.approx(0.15 * 1.3, abs=1e-3)
    assert float(c.params.wet.p) == pytest.approx(7.3)  # kept from the base preset


def test_calibration_errors():
    img = np.full((10, 10, 3), 0.5)
    with pytest.raises(ValueError, match="outside the 10x10 image"):
        calibrate(img, img, boxes=[(0, 0, 20, 5)])
    with pytest.raises(ValueError, match="black"):
        calibrate(np.zeros((10, 10, 3)), img, boxes=[(0, 0, 5, 5)])


def test_calibrate_command(tmp_path, capsys):
    from PIL import Image

    from jaxfur.cli import main

    dry = np.zeros((20, 40, 3), np.uint8)
    wet = np.zeros((20, 40, 3), np.uint8)
    dry[:, :20], wet[:, :20] = 150, 110
    dry[:, 20:], wet[:, 20:] = 40, 60
    Image.fromarray(dry).save(tmp_path / "dry.png")
    Image.fromarray(wet).save(tmp_path / "wet.png")
    out = tmp_path / "p.json"
    argv = [
        "calibrate",
        "--dry",
        str(tmp_path / "dry.png"),
        "--wet",
        str(tmp_path / "wet.png"),
        "--box",
        "0,0,20,20",
        "--spec-box",
        "20,0,40,20",
        "--out",
        str(out),
    ]
    assert main(argv) == 0
    wd = jaxfur.WetDry.load(out)
    assert float(wd.wet.Kd) < float(wd.dry.Kd) and float(wd.wet.Ks) > float(wd.dry.Ks)
    assert (
        main(
            [
                "calibrate",
                "--dry",
                str(tmp_path / "dry.png"),
                "--wet",
                str(tmp_path / "wet.png"),
                "--box",
                "1,2,3",
            ]
        )
        == 2
    )
    assert "four integers" in capsys.readouterr().err
