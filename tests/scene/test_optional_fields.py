"""Parameter files written before a field existed still read (docs/model.md R29, R30, R32,
R34, R35, R36); the second lobe per side (R33)."""

import json

import pytest

from jaxfur import WetDry
from jaxfur.io import InputError
from jaxfur.scene._params_file import load_params


def _file(tmp_path, drop=(), **dry_changes):
    d = WetDry.default().to_dict()
    for side in ("dry", "wet"):
        d[side].update(dry_changes)
        for k in drop:
            del d[side][k]
    path = tmp_path / "p.json"
    path.write_text(json.dumps(d))
    return path


def test_a_file_without_tint_is_the_white_lobe(tmp_path):
    wd = load_params(_file(tmp_path, drop=("tint",)))
    assert float(wd.dry.tint) == float(wd.wet.tint) == 0.0


def test_a_file_with_tint_keeps_it_and_checks_it(tmp_path):
    assert float(load_params(_file(tmp_path, tint=0.25)).wet.tint) == 0.25
    with pytest.raises(InputError, match=r"tint.*\[0, 1\]"):
        load_params(_file(tmp_path, tint=1.5))


def test_other_fields_are_still_required(tmp_path):
    with pytest.raises(InputError, match="missing field.*Kdskin"):
        load_params(_file(tmp_path, drop=("Kdskin",)))


def test_a_file_without_the_second_lobe_has_none(tmp_path):
    """Files written before R32 (no Ks2, p2) read as the thesis' model; values are checked."""
    wd = load_params(_file(tmp_path, drop=("Ks2", "p2")))
    assert float(wd.dry.Ks2) == float(wd.wet.Ks2) == 0.0 and float(wd.dry.p2) == 80.0
    assert float(load_params(_file(tmp_path, Ks2=0.3, p2=40.0)).wet.p2) == 40.0
    with pytest.raises(InputError, match=r"Ks2.*>= 0"):
        load_params(_file(tmp_path, Ks2=-0.1))
    with pytest.raises(InputError, match="Ks2"):
        load_params(_file(tmp_path, Ks2=1e4))  # over the files' limit


def test_the_second_lobe_varies_with_wetness_in_files(tmp_path):
    """R33: a file gives the second lobe per side (a wetter, sharper wet lobe reads back);
    given on one side only it is an error naming both, not a lobe silently off on the
    other."""
    d = WetDry.default().to_dict()
    d["dry"].update(Ks2=0.2, p2=30.0)
    d["wet"].update(Ks2=0.5, p2=70.0)
    path = tmp_path / "w.json"
    path.write_text(json.dumps(d))
    wd = load_params(path)
    assert (float(wd.dry.Ks2), float(wd.wet.Ks2), float(wd.wet.p2)) == (0.2, 0.5, 70.0)
    del d["wet"]["Ks2"]
    path.write_text(json.dumps(d))
    with pytest.raises(InputError, match=r"dry.Ks2 is given but wet.Ks2 is not.*R33"):
        load_params(path)


def test_a_file_without_the_facet_exponent_has_none(tmp_path):
    """Files written before R34 (no q2) read with every facet alike (q2 = 0); its values
    are checked, and it is given on both sides or neither."""
    wd = load_params(_file(tmp_path, drop=("q2",)))
    assert float(wd.dry.q2) == float(wd.wet.q2) == 0.0
    assert float(load_params(_file(tmp_path, Ks2=0.3, q2=12.0)).wet.q2) == 12.0
    with pytest.raises(InputError, match=r"q2.*>= 0"):
        load_params(_file(tmp_path, q2=-1.0))
    d = WetDry.default().to_dict()
    del d["dry"]["q2"]
    path = tmp_path / "q.json"
    path.write_text(json.dumps(d))
    with pytest.raises(InputError, match=r"wet.q2 is given but dry.q2 is not"):
        load_params(path)


def test_a_file_without_the_back_scattering_exponent_has_none(tmp_path):
    """Files written before R35 (no qK) read as the thesis' lobe (qK = 0); its values are
    checked (it is shared by dry and wet, like tint)."""
    wd = load_params(_file(tmp_path, drop=("qK",)))
    assert float(wd.dry.qK) == float(wd.wet.qK) == 0.0
    assert float(load_params(_file(tmp_path, qK=2.5)).dry.qK) == 2.5
    with pytest.raises(InputError, match=r"qK.*>= 0"):
        load_params(_file(tmp_path, qK=-0.5))


def test_a_file_without_the_view_terminator_has_none(tmp_path):
    """Files written before R36 (no wview) read as the thesis' surface shadow (wview = 0);
    its values are checked (shared by dry and wet, in [0, 1])."""
    wd = load_params(_file(tmp_path, drop=("wview",)))
    assert float(wd.dry.wview) == float(wd.wet.wview) == 0.0
    assert float(load_params(_file(tmp_path, wview=0.25)).dry.wview) == 0.25
    with pytest.raises(InputError, match=r"wview"):
        load_params(_file(tmp_path, wview=1.5))
