"""The package layout: imports only point down the layers, every package is installed."""

import ast
import pathlib
import tomllib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
RBX = ROOT / "rbx"

# Lower number = lower layer. A module may import its own package and any lower layer.
LAYERS = {
    "core": 0,
    "kinematics": 1,
    "actuation": 1,
    "sim": 2,
    "control": 3,
    "analysis": 3,
    "identification": 3,
    "systems": 4,
    "robots": 4,
    "contact": 5,
    "viz": 6,
    "run": 7,
}


def _package_of(path: pathlib.Path) -> str | None:
    rel = path.relative_to(RBX).parts
    return rel[0] if len(rel) > 1 else None


def _imported_packages(path: pathlib.Path):
    """(lineno, package) for every rbx package a module imports (absolute or relative)."""
    tree = ast.parse(path.read_text())
    pkg = _package_of(path)
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level == 0 and node.module and node.module.split(".")[0] == "rbx":
                parts = node.module.split(".")[1:]
            elif node.level == 1:
                parts = [pkg] if pkg else (node.module or "").split(".")
            elif node.level == 2:
                parts = (node.module or "").split(".")
            else:
                continue
            if parts and parts[0]:
                yield node.lineno, parts[0]
            elif node.level >= 1:  # `from .. import x`
                for alias in node.names:
                    yield node.lineno, alias.name
        elif isinstance(node, ast.Import):
            for alias in node.names:
                parts = alias.name.split(".")
                if parts[0] == "rbx" and len(parts) > 1:
                    yield node.lineno, parts[1]
                if parts[0] == "rbx_experiments":
                    yield node.lineno, "rbx_experiments"


def _library_modules():
    return sorted(p for p in RBX.rglob("*.py") if _package_of(p) is not None)


def test_every_subpackage_has_a_layer():
    subpackages = {p.name for p in RBX.iterdir() if (p / "__init__.py").exists()}
    assert subpackages <= set(LAYERS), subpackages - set(LAYERS)


@pytest.mark.parametrize("path", _library_modules(), ids=lambda p: str(p.relative_to(ROOT)))
def test_imports_point_down(path):
    own = _package_of(path)
    for lineno, target in _imported_packages(path):
        if target == "rbx_experiments":
            assert own == "run", f"{path}:{lineno} imports the experiments"
            continue
        if target not in LAYERS or target == own:
            continue
        assert LAYERS[target] < LAYERS[own], (
            f"{path.relative_to(ROOT)}:{lineno}: {own} (layer {LAYERS[own]}) imports "
            f"{target} (layer {LAYERS[target]})"
        )


def _cross_package_imports(source: str, own: str | None):
    """(lineno, package, module path below it) for every import of another rbx package
    in ``source``, a module of package ``own`` (None: outside rbx)."""
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom):
            if node.level == 0 and node.module and node.module.split(".")[0] == "rbx":
                parts = node.module.split(".")[1:]
            elif node.level == 2 and node.module and own is not None:
                parts = node.module.split(".")
            else:
                continue
            if parts and parts[0] in LAYERS and parts[0] != own:
                yield node.lineno, parts[0], parts[1:]
        elif isinstance(node, ast.Import):
            for alias in node.names:
                parts = alias.name.split(".")
                if parts[0] == "rbx" and len(parts) > 1 and parts[1] != own:
                    yield node.lineno, parts[1], parts[2:]


def _module_paths():
    return _library_modules() + sorted((ROOT / "experiments").glob("*.py"))


@pytest.mark.parametrize("path", _module_paths(), ids=lambda p: str(p.relative_to(ROOT)))
def test_other_packages_only_through_their_faces(path):
    # a package's face is its __init__; the names rbx's own packages share and users do
    # not need live in an explicit internal face, <package>/internal.py
    own = _package_of(path) if path.is_relative_to(RBX) else None
    for lineno, target, below in _cross_package_imports(path.read_text(), own):
        assert below in ([], ["internal"]), (
            f"{path.relative_to(ROOT)}:{lineno} imports rbx.{'.'.join([target, *below])}: "
            f"import from rbx.{target} or rbx.{target}.internal"
        )


def test_the_face_check_sees_private_imports():
    src = "from ..core._system import System\nimport rbx.robots._urdf\nfrom . import _x\n"
    found = [(t, b) for _, t, b in _cross_package_imports(src, "sim")]
    assert found == [("core", ["_system"]), ("robots", ["_urdf"])]


def test_every_package_is_installed():
    listed = set(
        tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]
    )
    found = {"rbx"} | {
        "rbx." + ".".join(p.parent.relative_to(RBX).parts)
        for p in RBX.rglob("__init__.py")
        if p.parent != RBX
    }
    assert found | {"rbx_experiments"} == listed


def test_no_name_under_two_public_paths():
    import rbx

    seen = {}
    for ns_name in [
        "core",
        "sim",
        "kinematics",
        "actuation",
        "control",
        "analysis",
        "identification",
        "run",
    ]:
        ns = getattr(rbx, ns_name)
        for name in dir(ns):
            if name.startswith("_"):
                continue
            obj = getattr(ns, name)
            if isinstance(obj, type(rbx)):  # a submodule
                continue
            seen.setdefault(name, []).append(ns_name)
    for name in dir(rbx):
        if not name.startswith("_") and not isinstance(getattr(rbx, name), type(rbx)):
            seen.setdefault(name, []).append("rbx")
    dup = {k: v for k, v in seen.items() if len(v) > 1}
    assert not dup, dup


def test_every_experiment_module_is_registered():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    registered = project["entry-points"]["rbx.experiments"]
    modules = {p.stem for p in (ROOT / "experiments").glob("*.py") if not p.name.startswith("_")}
    assert set(registered) == modules
    assert all(v == f"rbx_experiments.{k}" for k, v in registered.items())
