"""The layout's rules, read from the sources (no import runs): dependencies point down the
README's table, nothing imports a ``cmd_*`` module but the CLI's own table, no two modules import
each other (directly or round a cycle), and the README's layout table matches the tree."""

from __future__ import annotations

import ast
import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGE_FOLDERS = ("bench", "calibration", "drivers", "geom", "motion", "rig", "runtime", "sim")


def _modules() -> dict[str, Path]:
    """``vrfighter.x.y`` -> source file, for every module of the package folders."""
    found = {"vrfighter": REPO / "vrfighter" / "__init__.py"}
    for top in PACKAGE_FOLDERS:
        root = REPO / top
        for path in root.rglob("*.py") if root.is_dir() else ():
            parts = list(path.relative_to(REPO).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            found[".".join(["vrfighter", *parts])] = path
    return found


def _imports(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """The modules of ours that ``name`` imports anywhere in its file (lazy imports included)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            targets = [f"{mod}.{alias.name}" for alias in node.names] + [mod]
        else:
            continue
        for target in targets:
            while target and target not in modules:
                target = target.rpartition(".")[0]
            if target and target != name:
                out.add(target)
    return out


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {name: _imports(name, path, modules) for name, path in modules.items()}


def _is_package_of(package: str, module: str) -> bool:
    return module.startswith(package + ".")


def test_only_the_cli_table_imports_cmd_modules():
    offenders = []
    for name, deps in _graph().items():
        for dep in deps:
            if dep.rpartition(".")[2].startswith("cmd_") and not name.startswith("vrfighter.runtime.cli"):
                offenders.append(f"{name} imports {dep}")
            if (dep.rpartition(".")[2].startswith("cmd_") and name.rpartition(".")[2].startswith("cmd_")):
                offenders.append(f"{name} imports {dep} (one command module imports another)")
    assert offenders == []


def test_no_import_cycles():
    """A package's ``__init__`` re-exporting its own submodules is not a cycle; any other loop is."""
    graph = _graph()
    edges = {name: {d for d in deps if not _is_package_of(d, name) and not _is_package_of(name, d)}
             for name, deps in graph.items()}
    index, low, stack, on_stack, cycles = {}, {}, [], set(), []

    def strongconnect(v, counter=[0]):  # Tarjan's strongly connected components
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                strongconnect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for v in sorted(edges):
        if v not in index:
            strongconnect(v)
    assert cycles == []


#: Which top-level folder may import which (the README's table, top to bottom); ``tests`` aside.
MAY_IMPORT = {
    "geom": set(),
    "motion": {"geom"},
    "drivers": set(),
    "rig": {"geom", "drivers"},  # drivers: their own parsers judge the rig file's device tables
    "calibration": {"rig", "geom", "drivers", "motion"},
    "sim": {"drivers", "rig", "geom"},
    "runtime": {"geom", "motion", "drivers", "rig", "calibration", "sim"},
    "bench": {"geom", "motion", "drivers", "rig", "calibration", "sim", "runtime"},
}


def test_dependencies_point_down_the_table():
    offenders = []
    for name, deps in _graph().items():
        parts = name.split(".")
        if len(parts) < 2 or parts[1] not in MAY_IMPORT:
            continue
        for dep in deps:
            dparts = dep.split(".")
            if len(dparts) < 2 or dparts[1] == parts[1]:
                continue
            cli_runs_the_bench = name.startswith("vrfighter.runtime.cli") and dparts[1] == "bench"
            if dparts[1] not in MAY_IMPORT[parts[1]] and not cli_runs_the_bench:
                offenders.append(f"{name} imports {dep}")
    assert offenders == []


def test_bench_does_not_drive_the_cli():
    """Benchmarks call the library; the start-up bench, whose subject is the command line, only
    reads the CLI's table of subcommand names (it times the CLI in subprocesses)."""
    for name, deps in _graph().items():
        if name.startswith("vrfighter.bench") and name != "vrfighter.bench.bench_startup":
            assert not any(d.startswith("vrfighter.runtime.cli") for d in deps), name


def _readme_layout_rows() -> list[str]:
    text = (REPO / "README.md").read_text(encoding="utf-8")
    section = text[text.index("## Architecture"):]
    section = section[: section.find("\n## ", 4)] if "\n## " in section[4:] else section
    return re.findall(r"^\| `([\w/]+/)` \|", section, re.M)


def test_the_readme_layout_table_matches_the_tree():
    rows = {r.rstrip("/") for r in _readme_layout_rows()}
    tree = {"vrfighter", "tests"}
    for top in PACKAGE_FOLDERS:
        root = REPO / top
        if (root / "__init__.py").is_file():
            tree.add(top)
            tree.update(str(p.parent.relative_to(REPO)) for p in root.rglob("__init__.py") if p.parent != root)
    assert rows == tree
