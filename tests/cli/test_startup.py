"""The console's start-up (``cli._startup``): the collector held off while JAX is imported,
then the imports frozen and the collector back on; ``main`` (a library caller's, a test's)
leaves the collector alone."""

import gc

import pytest

from jaxfur.cli import _interrupt, _main, _startup


@pytest.fixture
def restore_gc():
    was = gc.isenabled()
    yield
    gc.unfreeze()
    (gc.enable if was else gc.disable)()
    _startup._held = False


def test_hold_then_settle_freezes_and_turns_the_collector_back_on(restore_gc):
    gc.enable()
    _startup.hold()
    assert not gc.isenabled()
    before = gc.get_freeze_count()
    _startup.settle()
    assert gc.isenabled() and gc.get_freeze_count() > before
    _startup.settle()  # once only
    assert gc.isenabled()


def test_settle_without_hold_changes_nothing(restore_gc):
    gc.enable()
    before = gc.get_freeze_count()
    _startup.settle()
    assert gc.isenabled() and gc.get_freeze_count() == before


def test_the_console_holds_the_collector_and_main_settles_it(restore_gc, monkeypatch, tmp_path):
    """``console`` turns the collector off before ``main`` runs; ``main``'s command runs with
    it on again (a bad scene path: exit 2 after the arguments are parsed)."""
    seen = {}

    def exit_process(code):
        seen["code"] = code
        raise SystemExit(code)

    real_main = _main.main

    def main(argv=None):
        seen["held"] = not gc.isenabled()
        code = real_main(["render", "--scene", str(tmp_path / "no.toml"), "--out",
                          str(tmp_path / "o.png")])  # fmt: skip
        seen["on_after"] = gc.isenabled()
        return code

    gc.enable()
    monkeypatch.setattr(_interrupt, "exit_process", exit_process)
    monkeypatch.setattr(_main, "main", main)
    with pytest.raises(SystemExit):
        _main.console()
    assert seen == {"held": True, "on_after": True, "code": 2}


def test_the_console_bakes_ahead_for_the_scenes_of_the_command(restore_gc, monkeypatch, tmp_path):
    """After ``hold`` (the console), ``prebake`` starts the baking process for the
    command's scenes (a fit's targets' ``scene=``, else ``--scene``) with ``--preset``;
    without a cache folder, for a command without scenes, or from ``main`` alone, none."""
    import argparse

    from jaxfur.scene import _prebake

    started = []
    monkeypatch.setattr(_prebake, "start", lambda *a: started.append(a))
    fit = argparse.Namespace(
        scene="s.toml", target=["a.npy:fu=0", "b.npy:fu=1:scene=t.toml", "c.npy:fu=1"]
    )
    render = argparse.Namespace(scene=None, preset="tiger")
    _startup.prebake(fit, tmp_path)  # not the console: nothing
    assert started == []
    gc.enable()
    _startup.hold()
    _startup.prebake(fit, tmp_path)
    _startup.prebake(render, tmp_path)
    _startup.prebake(render, None)
    _startup.prebake(argparse.Namespace(manifest="m.toml"), tmp_path)
    assert started == [(["s.toml", "t.toml"], tmp_path, None), ([None], tmp_path, "tiger")]
