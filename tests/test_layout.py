"""Spec of the layout: the method, the toy, the experiment and the evidence, with imports only downward.

The layout is the architecture (README, "Where things are"). This module reads every import of
the project's modules from their syntax trees (those inside functions too) and pins the rules:

    method (moh, flow, consensus, policy)   torch and the method only
    toy (toy_env, experts)                  numpy, pymunk, gymnasium, the toy
    experiment/                             the method, the toy, the experiment; never evidence/
    evidence/                               everything above; trains nothing
    train_toy.py                            the experiment, and evidence/ to print its tables

with no cycle and nothing that reaches into benchmarks/ or tests/. `python tests/test_layout.py`
prints each module's floor (how many floors of the project's modules lie under it).
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
METHOD = {"moh", "flow", "consensus", "policy"}
TOY = {"toy_env", "experts"}
THIRD_PARTY = {"method": {"torch"}, "toy": {"numpy", "pymunk", "gymnasium"}}


def project_modules() -> dict[str, Path]:
    """Dotted module name -> file, for the top level and the two packages."""
    mods = {p.stem: p for p in ROOT.glob("*.py")}
    for pkg in ("experiment", "evidence"):
        mods.update({f"{pkg}.{p.stem}" if p.stem != "__init__" else pkg: p for p in (ROOT / pkg).glob("*.py")})
    return mods


def imports_of(path: Path) -> set[str]:
    """Every module `path` imports, at the top or inside a function, as dotted names
    (`from experiment import training` gives experiment.training)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            out.add(node.module)
            out |= {f"{node.module}.{a.name}" for a in node.names}
    return out


def project_imports(name: str, mods: dict[str, Path]) -> set[str]:
    return {m for m in imports_of(mods[name]) if m in mods and m != name}


def layer(name: str) -> str:
    if name in METHOD:
        return "method"
    if name in TOY:
        return "toy"
    return name.split(".")[0] if "." in name or name in ("experiment", "evidence") else name


def import_graph(mods: dict[str, Path]) -> dict[str, set[str]]:
    return {m: project_imports(m, mods) for m in mods}


def floors(graph: dict[str, set[str]]) -> dict[str, int]:
    """Each module's floor: 0 for one that imports none of the project, else one above its highest
    import. A cycle has no floors: ValueError naming its modules."""
    floor: dict[str, int] = {}
    while len(floor) < len(graph):
        ready = [m for m in graph if m not in floor and graph[m] <= set(floor)]
        if not ready:
            raise ValueError(f"an import cycle among {sorted(m for m in graph if m not in floor)}")
        for m in ready:
            floor[m] = 1 + max((floor[d] for d in graph[m]), default=-1)
    return floor


MODS = project_modules()


def test_the_top_level_holds_the_method_the_toy_and_the_script_only():
    assert sorted(p.name for p in ROOT.glob("*.py")) == sorted(
        f"{m}.py" for m in (*METHOD, *TOY, "train_toy"))
    assert len(list(ROOT.glob("*.py"))) <= 8


def test_the_project_imports_have_no_cycle():
    floors(import_graph(MODS))


@pytest.mark.parametrize("name", sorted(m for m in MODS if layer(m) in ("method", "toy")))
def test_the_method_and_the_toy_import_only_their_own_layer_and_its_libraries(name):
    own = METHOD if layer(name) == "method" else METHOD | TOY
    for m in imports_of(MODS[name]):
        top = m.split(".")[0]
        assert top in sys.stdlib_module_names or top in THIRD_PARTY[layer(name)] or top in own, (name, m)


@pytest.mark.parametrize("name", sorted(m for m in MODS if layer(m) == "experiment"))
def test_the_experiment_never_imports_the_evidence(name):
    bad = [m for m in project_imports(name, MODS) if layer(m) in ("evidence", "train_toy")]
    assert not bad, f"{name} imports {bad}: the experiment runs below what reads its results"


@pytest.mark.parametrize("name", sorted(m for m in MODS if layer(m) == "evidence"))
def test_the_evidence_never_imports_the_script(name):
    assert "train_toy" not in project_imports(name, MODS)


@pytest.mark.parametrize("name", sorted(MODS))
def test_nothing_reaches_into_benchmarks_or_tests_or_edits_the_import_path(name):
    text = MODS[name].read_text()
    assert "sys.path" not in text, name
    assert not [m for m in imports_of(MODS[name]) if m.split(".")[0] in ("benchmarks", "tests", "conftest")], name


def test_a_cycle_is_found_and_named():
    """The checker itself: two modules importing each other have no floors."""
    assert floors({"a": {"b"}, "b": set()}) == {"a": 1, "b": 0}
    with pytest.raises(ValueError, match=r"cycle among \['a', 'b'\]"):
        floors({"a": {"b"}, "b": {"a"}, "c": set()})


if __name__ == "__main__":
    for mod, fl in sorted(floors(import_graph(MODS)).items(), key=lambda kv: (kv[1], kv[0])):
        print(f"floor {fl:2d}  {mod:28s} <- {', '.join(sorted(project_imports(mod, MODS))) or '-'}")
