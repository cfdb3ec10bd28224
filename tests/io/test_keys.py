"""Typed key tables: TOML booleans are not numbers, floats are not integers, strings are
not numbers; every message names the key, the value and what is allowed."""

import math

import pytest

from jaxfur.io import Bool, Float, InputError, Int, ListOf, Path, Str, Vec, check_table, show

KEYS = {
    "width": Int(1, 8192),
    "fov": Float(0.0, 180.0, lo_open=True, hi_open=True),
    "eye": Vec(3),
    "up": Vec(3, nonzero=True),
    "color": Vec(3, 0.0, 1e4),
    "mode": Str(("a", "b")),
    "file": Path("an image file name", names=("rain",)),
    "flag": Bool(),
    "targets": ListOf(Str(), "'IMAGE:fu=F' strings"),
}


@pytest.mark.parametrize(
    "key,value,message",
    [
        ("width", True, "width = true: expected an integer from 1 to 8192"),
        ("width", 64.5, "width = 64.5: expected an integer from 1 to 8192"),
        ("width", "64", 'width = "64": expected an integer from 1 to 8192'),
        ("width", 0, "width = 0: expected an integer from 1 to 8192"),
        ("fov", math.nan, "fov = nan: expected a number in (0, 180)"),
        ("fov", 180, "fov = 180: expected a number in (0, 180)"),
        ("fov", [30], "fov = [30]: expected a number in (0, 180)"),
        ("eye", [1, "a", 2], 'eye = [1, "a", 2]: expected a list of 3 finite numbers'),
        ("eye", [1, 2], "eye = [1, 2]: expected a list of 3 finite numbers"),
        ("eye", [1, True, 2], "eye = [1, true, 2]: expected a list of 3 finite numbers"),
        ("up", [0, 0, 0], "up = [0, 0, 0]: expected a list of 3 finite numbers, not all zero"),
        ("color", [1, 1, math.inf], "color = [1, 1, inf]: expected a list of 3 finite numbers in"),
        ("color", [-1, 1, 1], "color = [-1, 1, 1]: expected a list of 3 finite numbers in [0,"),
        ("mode", "c", 'mode = "c": expected one of "a", "b"'),
        ("file", 5, 'file = 5: expected "rain" or an image file name'),
        ("file", "", 'file = "": expected "rain" or an image file name'),
        ("flag", 1, "flag = 1: expected true or false"),
        ("targets", "x:fu=0", 'targets = "x:fu=0": expected a non-empty list of \'IMAGE'),
        ("targets", [], "targets = []: expected a non-empty list"),
    ],
)
def test_wrong_values_name_key_value_and_what_is_allowed(key, value, message):
    with pytest.raises(InputError) as e:
        check_table({key: value}, KEYS, "s.toml: [camera]")
    assert str(e.value).startswith("s.toml: [camera] " + message), str(e.value)


def test_good_values_are_converted():
    v = check_table(
        {"width": 64, "fov": 30, "eye": [1, 2, 3], "file": "rain", "flag": False},
        KEYS,
        "s.toml: [camera]",
    )
    assert v == {"width": 64, "fov": 30.0, "eye": (1.0, 2.0, 3.0), "file": "rain", "flag": False}
    assert type(v["fov"]) is float and type(v["width"]) is int


def test_unknown_keys_and_tables():
    with pytest.raises(InputError, match=r"\[camera\]: unknown key\(s\) widht; allowed: color"):
        check_table({"widht": 1}, KEYS, "s.toml: [camera]")
    with pytest.raises(InputError, match=r"lights\[0\] = 5: expected a table"):
        check_table(5, KEYS, "s.toml: lights[0]", sep=".")
    with pytest.raises(InputError, match=r"lights\[0\]\.width = true"):
        check_table({"width": True}, KEYS, "s.toml: lights[0]", sep=".")


def test_show_is_one_short_line():
    assert show("a\nb") == '"a b"'
    assert len(show(list(range(100)))) == 60 and show(list(range(100))).endswith("...")
    assert show({"a": [1.5, -math.inf]}) == "{a = [1.5, -inf]}"
