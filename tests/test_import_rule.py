"""DESIGN.md's import rules, checked on the parsed source: pipeline imports neither sim nor
bench; sim imports neither pipeline nor bench; formats imports none of the three; stages
never import each other; and no module of the tree takes part in an import cycle."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("formats", "sim", "pipeline", "bench")
FORBIDDEN = {
    "pipeline": {"sim", "bench"},
    "sim": {"pipeline", "bench"},
    "formats": {"sim", "pipeline", "bench"},
}


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def is_package(name: str) -> bool:
    return (ROOT / Path(*name.split(".")) / "__init__.py").is_file()


def is_module(name: str) -> bool:
    return is_package(name) or (ROOT / Path(*name.split("."))).with_suffix(".py").is_file()


def typing_only_nodes(tree: ast.AST) -> set[int]:
    """ids of the nodes under `if TYPE_CHECKING:`: imports for annotations only."""
    out: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            out |= {id(n) for child in node.body for n in ast.walk(child)}
    return out


def imports_of(path: Path, typing_only: bool = True) -> set[str]:
    """Modules of the tree that a file imports (anywhere in it: lazy imports count), and
    the top-level names of everything else it imports; without `typing_only`, leaving out
    the imports under `if TYPE_CHECKING:`, which never run."""
    here = module_name(path)
    package = here if path.name == "__init__.py" else here.rpartition(".")[0]
    out: set[str] = set()
    tree = ast.parse(path.read_text(), filename=str(path))
    skip = set() if typing_only else typing_only_nodes(tree)
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            out |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(base)
                module = f"{base}.{node.module}" if node.module else base
            else:
                module = node.module
            for alias in node.names:
                sub = f"{module}.{alias.name}"
                out.add(sub if is_module(sub) else module)
    return out


def tree_files() -> list[Path]:
    return sorted(f for p in PACKAGES for f in (ROOT / p).rglob("*.py"))


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_import_rule(package):
    files = sorted((ROOT / package).rglob("*.py"))
    assert files, f"{package}/ has no Python files"
    bad = {
        str(f.relative_to(ROOT)): sorted(
            {name.split(".")[0] for name in imports_of(f)} & FORBIDDEN[package]
        )
        for f in files
    }
    assert {k: v for k, v in bad.items() if v} == {}


def test_pipeline_reads_no_truth():
    for f in (ROOT / "pipeline").rglob("*.py"):
        assert "truth/" not in f.read_text(), f"{f} mentions truth/"


def stage_modules() -> set[str]:
    """pipeline modules that declare a stage (NAME, INPUTS, OUTPUTS and main)."""
    found = set()
    for f in (ROOT / "pipeline").glob("*.py"):
        tree = ast.parse(f.read_text())
        names = {
            t.id
            for n in tree.body
            if isinstance(n, ast.Assign)
            for t in n.targets
            if isinstance(t, ast.Name)
        }
        names |= {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
        if {"NAME", "INPUTS", "OUTPUTS", "main"} <= names:
            found.add(module_name(f))
    return found


def test_stages_never_import_each_other():
    stages = stage_modules()
    assert {"pipeline.frames", "pipeline.sfm", "pipeline.unwrap", "pipeline.fuse"} <= stages
    bad = {
        s: sorted(imports_of(ROOT / Path(*s.split(".")).with_suffix(".py")) & stages)
        for s in stages
    }
    assert {k: v for k, v in bad.items() if v} == {}


def import_graph() -> dict[str, set[str]]:
    ours = {module_name(f) for f in tree_files()}
    # Annotation-only imports (under `if TYPE_CHECKING:`) never run, so they make no
    # cycle; every import that can run, lazy ones included, does.
    return {
        module_name(f): imports_of(f, typing_only=False) & ours - {module_name(f)}
        for f in tree_files()
    }


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_annotation_only_imports_are_told_apart():
    tree = ast.parse(
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import a\nimport b\n"
    )
    skipped = typing_only_nodes(tree)
    names = {n.names[0].name for n in ast.walk(tree) if isinstance(n, ast.Import)}
    kept = {
        n.names[0].name
        for n in ast.walk(tree)
        if isinstance(n, ast.Import) and id(n) not in skipped
    }
    assert names == {"a", "b"} and kept == {"b"}


def test_the_cycle_finder_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycles_anywhere_in_the_tree():
    graph = import_graph()
    assert "bench.cli" in graph and "formats.files" in graph["pipeline.frames"]
    assert cycles(graph) == []
