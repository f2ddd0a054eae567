"""The shape of the experiment modules: thin, and none imports another."""

import ast
from pathlib import Path

import pytest

EXPERIMENTS = Path(__file__).resolve().parents[2] / "experiments"
KINDS = sorted(p.stem for p in EXPERIMENTS.glob("*.py") if not p.name.startswith("_"))
THIN = KINDS  # every experiment kind follows the contract


def _tree(name):
    return ast.parse((EXPERIMENTS / f"{name}.py").read_text())


@pytest.mark.parametrize("name", KINDS)
def test_no_experiment_imports_another(name):
    for node in ast.walk(_tree(name)):
        if isinstance(node, ast.ImportFrom) and node.level == 1:
            targets = [node.module] if node.module else [a.name for a in node.names]
            for t in targets:
                assert t.split(".")[0].startswith("_"), f"{name} imports experiment {t}"
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            parts = node.module.split(".")
            if parts[0] == "rbx_experiments" and len(parts) > 1:
                assert parts[1].startswith("_"), f"{name} imports experiment {node.module}"


def _signature(fn: ast.FunctionDef) -> list[str]:
    """The names of a function's positional parameters."""
    return [a.arg for a in fn.args.posonlyargs + fn.args.args]


@pytest.mark.parametrize("name", THIN)
def test_thin_experiment_contract(name):
    """Config and the three steps the runner calls, each of one signature:
    compute(cfg, ctx=None), figures(result, run), summarize(result)."""
    tree = _tree(name)
    top = {n.name: n for n in tree.body if isinstance(n, ast.FunctionDef | ast.ClassDef)}
    assert {"Config", "compute", "summarize", "figures"} <= set(top)
    assert "run" not in top, f"{name}: the runner wires the steps (no run function)"
    compute = top["compute"]
    assert _signature(compute) == ["cfg", "ctx"], f"{name}.compute{_signature(compute)}"
    assert isinstance(compute.args.defaults[-1], ast.Constant), f"{name}: ctx defaults to None"
    assert compute.args.defaults[-1].value is None
    assert len(_signature(top["figures"])) == 2, f"{name}.figures{_signature(top['figures'])}"
    assert not top["figures"].args.kwonlyargs, f"{name}.figures takes options from the result"
    assert len(_signature(top["summarize"])) == 1, f"{name}.summarize"
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef):
            lines = node.end_lineno - node.lineno + 1
            assert lines <= 80, f"{name}.{node.name} has {lines} lines"
