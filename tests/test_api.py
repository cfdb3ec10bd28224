"""The package's shape: imports, namespaces, the lazy top-level API, the layering rule."""

import ast
import importlib
import importlib.metadata
import json
import os
import pathlib
import pkgutil
import subprocess
import sys
import textwrap
import tomllib
import types

import pytest

import jaxfur

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "jaxfur"
# the data flow: each subpackage imports only those before it (README, layout)
ORDER = ("io", "model", "scene", "gl", "render", "fitting", "cli")


def test_the_subpackages_are_the_data_flow():
    found = {m.name for m in pkgutil.iter_modules([str(PACKAGE)]) if m.ispkg}
    assert found == set(ORDER)


# -- a fresh interpreter: every subpackage imports, nothing starts a backend ---------------

_FRESH = textwrap.dedent(
    """
    import importlib, json, os, sys

    ORDER = {order!r}
    out = {{}}

    def backends_started():
        if "jax" not in sys.modules:
            return False
        from jax._src import xla_bridge as xb  # private: guarded below

        f = getattr(xb, "backends_are_initialized", None)
        if f is not None:
            return bool(f())
        return bool(getattr(xb, "_backends", None))

    import jaxfur

    out["jax_after_import_jaxfur"] = "jax" in sys.modules
    for sub in ORDER:
        for name in [m for m in sys.modules if m == "jaxfur" or m.startswith("jaxfur.")]:
            del sys.modules[name]
        try:
            importlib.import_module("jaxfur." + sub)
            out[sub] = "backend started" if backends_started() else "ok"
            out["optimistix_after_" + sub] = "optimistix" in sys.modules
        except Exception as e:
            out[sub] = f"{{type(e).__name__}}: {{e}}"
    import jaxfur
    import jaxfur.cli

    try:
        jaxfur.cli.main(["--help"])
        out["help"] = "returned"
    except SystemExit as e:
        out["help"] = "exit " + str(e.code)
    out["backend_after_help"] = backends_started()
    # the observable consequence: XLA_FLAGS chosen after the imports still count
    os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=2"
    import jax

    out["devices"] = jax.device_count()
    print("RESULT " + json.dumps(out))
    """
)


@pytest.fixture(scope="module")
def fresh():
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "JAX_ENABLE_X64")}
    env["JAX_PLATFORMS"] = "cpu"
    r = subprocess.run(
        [sys.executable, "-c", _FRESH.format(order=ORDER)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    line = [x for x in r.stdout.splitlines() if x.startswith("RESULT ")][-1]
    return json.loads(line[len("RESULT ") :])


@pytest.mark.parametrize("sub", ORDER)
def test_each_subpackage_imports_alone_and_starts_no_backend(fresh, sub):
    assert fresh[sub] == "ok", f"import jaxfur.{sub}: {fresh[sub]}"


def test_the_default_fit_path_imports_no_optimistix(fresh):
    """``jaxfur.fitting`` (and so ``jaxfur fit``) loads optimistix only for its solvers:
    0.2 s of every command; the lazy names still resolve."""
    assert not any(v for k, v in fresh.items() if k.startswith("optimistix_after_")), fresh
    import jaxfur.fitting as f

    assert f.LevenbergMarquardt.__module__ == "jaxfur.fitting._solvers"
    assert f.run_steps.__module__ == "jaxfur.fitting._stepping"
    with pytest.raises(AttributeError, match="no attribute 'not_a_name'"):
        f.not_a_name  # noqa: B018


def test_import_jaxfur_imports_no_jax_and_help_starts_no_backend(fresh):
    assert fresh["jax_after_import_jaxfur"] is False
    assert fresh["help"] == "exit 0"
    assert fresh["backend_after_help"] is False
    assert fresh["devices"] == 2, "XLA_FLAGS set after importing jaxfur were ignored"


# -- namespaces --------------------------------------------------------------------------


def _reexports(sub, lazy=True):
    """Names ``jaxfur/<sub>/__init__.py`` re-exports: ``from ._x import y as y``, and with
    ``lazy`` the keys of its ``_LAZY`` table (imported on first use)."""
    tree = ast.parse((PACKAGE / sub / "__init__.py").read_text())
    names = []
    for node in tree.body:
        if isinstance(node, ast.ImportFrom) and node.level == 1:
            for a in node.names:
                assert a.asname == a.name, f"jaxfur.{sub}: 'import {a.name} as {a.asname}'"
                names.append(a.name)
        elif lazy and isinstance(node, ast.Assign) and ast.unparse(node.targets[0]) == "_LAZY":
            names += ast.literal_eval(node.value)
    return names


@pytest.mark.parametrize("sub", ORDER)
def test_no_public_name_is_also_a_module(sub):
    pkg = importlib.import_module(f"jaxfur.{sub}")
    modules = {m.name for m in pkgutil.iter_modules(pkg.__path__)}
    public = [n for n in vars(pkg) if not n.startswith("_")]
    for name in public:
        value = getattr(pkg, name)
        if isinstance(value, types.ModuleType):
            if value.__name__.startswith(f"jaxfur.{sub}."):  # a module of the package itself
                assert value.__name__ == f"jaxfur.{sub}.{name}", name
            # (others: e.g. ``jaxtyping``, which the tests' import hook adds)
        else:
            assert name not in modules, f"jaxfur.{sub}.{name} is both a name and a module"
    # every module of the subpackage is private (behind the explicit re-exports)
    assert all(m.startswith("_") for m in modules), sorted(modules)
    assert set(_reexports(sub, lazy=False)) <= set(public)
    lazy = getattr(pkg, "_LAZY", {})
    assert all(n not in modules and m in modules for n, m in lazy.items()), lazy
    assert set(lazy) <= set(dir(pkg))


def test_no_top_level_name_is_also_a_module():
    modules = {m.name for m in pkgutil.iter_modules([str(PACKAGE)])}
    assert not set(jaxfur.__all__) & modules


def test_the_lazy_api_table_matches_the_subpackages():
    table = jaxfur._API
    assert set(table) <= set(ORDER)
    seen = {}
    for sub, names in table.items():
        assert len(set(names)) == len(names), f"{sub}: a name listed twice"
        exported = set(_reexports(sub))
        assert set(names) <= exported, f"{sub}: {sorted(set(names) - exported)} not re-exported"
        pkg = importlib.import_module(f"jaxfur.{sub}")
        for name in names:
            assert name not in seen, f"{name} listed for both {seen[name]} and {sub}"
            seen[name] = sub
            assert getattr(jaxfur, name) is getattr(pkg, name), name
    assert jaxfur.__all__ == sorted(seen)
    assert set(jaxfur.__all__) <= set(dir(jaxfur))
    with pytest.raises(AttributeError, match="no attribute 'not_a_name'"):
        jaxfur.not_a_name  # noqa: B018


def test_public_functions_and_classes_document_arguments_and_returns():
    """Sections on every name of the public API (issue 8, item 7): an ``Arguments``
    section on every function and class (exceptions aside), ``Returns`` on every function
    (NumPy's underlined headings or the older ``Arguments:`` form)."""
    import inspect
    import re

    def has(doc, section):
        return re.search(rf"^{section}(:|\n-+$)", doc, re.MULTILINE) is not None

    missing = []
    for names in jaxfur._API.values():
        for name in names:
            obj = getattr(jaxfur, name)
            if isinstance(obj, type) and issubclass(obj, Exception):
                continue
            doc = inspect.getdoc(obj) or ""
            if inspect.isfunction(obj) or isinstance(obj, type):
                if not has(doc, "Arguments"):
                    missing.append(f"{name}: Arguments")
                if inspect.isfunction(obj) and not has(doc, "Returns"):
                    missing.append(f"{name}: Returns")
    assert not missing, missing


def test_version_is_the_package_metadata():
    assert jaxfur.__version__ == importlib.metadata.version("jaxfur")
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert jaxfur.__version__ == project["version"], (
        "installed metadata is stale: reinstall (pip install -e .)"
    )


# -- the layering rule --------------------------------------------------------------------


def _imported_subpackages(source: str, module: str):
    """``(line, target subpackage)`` for every jaxfur import in ``source``, the text of
    module ``module`` (``"jaxfur.model._x"``; function-local imports included); names
    imported from the top level resolve through ``jaxfur._API``."""
    package = module.split(".")[:-1]  # "jaxfur.model._x" and "jaxfur.model.__init__"
    for node in ast.walk(ast.parse(source)):
        targets = []
        if isinstance(node, ast.Import):
            targets = [(a.name, None) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = ".".join(package[: len(package) - node.level + 1])
                mod = f"{base}.{node.module}" if node.module else base
            else:
                mod = node.module or ""
            targets = [(mod, a.name) for a in node.names]
        for mod, name in targets:
            where = mod.split(".")
            if where[0] != "jaxfur":
                continue
            if len(where) > 1:
                yield node.lineno, where[1]
            elif name in ORDER:
                yield node.lineno, name
            elif name in jaxfur._WHERE:
                yield node.lineno, jaxfur._WHERE[name]


# top-level private modules that import nothing of jaxfur: any subpackage may use them
LEAVES = ("_lazy",)


def test_no_subpackage_imports_one_after_it():
    bad = []
    for leaf in LEAVES:
        src = (PACKAGE / f"{leaf}.py").read_text()
        assert not list(_imported_subpackages(src, f"jaxfur.{leaf}")), leaf
    for sub in ORDER:
        for path in sorted((PACKAGE / sub).rglob("*.py")):
            module = ".".join(path.relative_to(ROOT).with_suffix("").parts)
            for line, target in _imported_subpackages(path.read_text(), module):
                if target in LEAVES:
                    continue
                if target not in ORDER or ORDER.index(target) > ORDER.index(sub):
                    bad.append(f"{path.relative_to(ROOT)}:{line} imports jaxfur.{target}")
    assert not bad, "\n".join(bad)


def test_the_layering_check_sees_relative_and_top_level_imports():
    """The check itself catches what it is meant to catch."""
    src = (
        "from ..scene import x\n"
        "from .. import fit\n"
        "import jaxfur.cli\n"
        "from . import _params\n"
        "from .._x import y\n"
        "from jaxfur import __version__\n"
    )
    found = [t for _, t in _imported_subpackages(src, "jaxfur.model._probe")]
    assert found == ["scene", "fitting", "cli", "model", "_x"]
    found = [t for _, t in _imported_subpackages("from .. import _API\n", "jaxfur.gl.__init__")]
    assert found == []
