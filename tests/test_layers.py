"""Dependencies between holodex_cli's subpackages flow one way.

Every module's imports (top-level and function-local alike, ``import`` and ``from ... import``,
relative ones resolved) are read with ``ast``; each module belongs to a unit (a subpackage, or a
top-level module). No unit may import one in a higher layer, and the units' import graph has no
cycle (which also orders the units within a layer).
"""

from __future__ import annotations

import ast
import collections
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "holodex_cli"

# unit -> layer; an import may go to the same layer or below, never above
LAYERS = {
    # base: artefacts, errors and small helpers
    "holodex_cli": 0,  # the package's __init__ (__version__)
    "errors": 0, "manifests": 0, "artefact_kinds": 0, "artifacts": 0, "imageops": 0, "stats": 0, "progress": 0, "words": 0,
    "threads": 0, "policy": 0, "registry": 0, "camera_preprocess": 0, "extras": 0,
    # core pieces: dataset store, models, the numpy/faiss-only VINN core, the bundle
    # (format + both writers)
    "io": 1, "models": 1, "vinn_core": 1, "bundle": 1,
    # stages: train is models' trainer; index + export (knn), act (runtime), sim, ablate, report
    "knn": 2, "runtime": 2, "sim": 2, "ablation": 2, "reporting": 2, "quickstart": 2, "peers": 2,
    # the command line
    "commands": 3, "cli": 4, "entry": 5, "__main__": 6,  # entry: the console script
}
# what the runtime may import of the package (it runs from a bundle alone)
RUNTIME_ALLOWED = ("holodex_cli.runtime", "holodex_cli.vinn_core.vinn", "holodex_cli.vinn_core.retrieval",
                   "holodex_cli.vinn_core.faiss_index", "holodex_cli.bundle.format",
                   "holodex_cli.imageops", "holodex_cli.registry", "holodex_cli.camera_preprocess",
                   "holodex_cli.extras")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path) -> set[str]:
    """Fully qualified holodex_cli modules (or names in them) that ``path`` imports."""
    name = _module_name(path)
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            found.add(target)
            found.update(f"{target}.{a.name}" for a in node.names)
    return {m for m in found if m == "holodex_cli" or m.startswith("holodex_cli.")}


def _unit(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def _graph() -> tuple[dict[str, set[str]], dict[tuple[str, str], set[str]]]:
    modules = {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}
    imports = {m: _imports(p) for m, p in modules.items()}
    edges: dict[tuple[str, str], set[str]] = collections.defaultdict(set)
    for m, targets in imports.items():
        for t in targets:
            while t not in modules and "." in t:  # a name imported from a module: the module
                t = t.rsplit(".", 1)[0]
            if _unit(t) != _unit(m):
                edges[(_unit(m), _unit(t))].add(f"{m} -> {t}")
    return imports, edges


def test_every_unit_has_a_layer():
    units = {_unit(_module_name(p)) for p in PACKAGE.rglob("*.py")}
    assert not units - set(LAYERS), f"declare a layer in LAYERS for {sorted(units - set(LAYERS))}"


def test_no_import_climbs_the_layers():
    _, edges = _graph()
    climbing = sorted(line for (a, b), lines in edges.items()
                      if LAYERS.get(b, -1) > LAYERS.get(a, -1) for line in lines)
    assert not climbing, "imports that climb the layers:\n" + "\n".join(climbing)


def test_no_cycle_between_units():
    _, edges = _graph()
    graph: dict[str, set[str]] = collections.defaultdict(set)
    for a, b in edges:
        graph[a].add(b)
    state: dict[str, int] = {}  # 1 on the stack, 2 done
    cycles: list[list[str]] = []

    def visit(path: list[str]) -> None:
        state[path[-1]] = 1
        for nxt in sorted(graph[path[-1]]):
            if state.get(nxt) == 1:
                cycles.append(path[path.index(nxt):] + [nxt])
            elif nxt not in state:
                visit(path + [nxt])
        state[path[-1]] = 2

    for node in sorted(graph):
        if node not in state:
            visit([node])
    report = []
    for cycle in cycles:
        report.append(" -> ".join(cycle))
        for a, b in zip(cycle, cycle[1:]):
            report.extend(f"    {line}" for line in sorted(edges[(a, b)]))
    assert not cycles, "cycles between subpackages:\n" + "\n".join(report)


def test_the_runtime_imports_only_the_vinn_core_the_bundle_format_and_imageops():
    imports, _ = _graph()
    bad = sorted(f"{m} -> {t}" for m, targets in imports.items() if _unit(m) == "runtime"
                 for t in targets
                 if not any(t == a or t.startswith(a + ".") for a in RUNTIME_ALLOWED))
    assert not bad, "the runtime imports beyond the VINN core, the bundle format and imageops:\n" + \
        "\n".join(bad)


def test_the_checker_sees_function_local_and_relative_imports(tmp_path):
    pkg = tmp_path / "holodex_cli" / "demo"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("from . import a\n")
    (pkg / "a.py").write_text("def f():\n    from ..knn import build\n    import holodex_cli.sim.world\n")
    global PACKAGE
    saved, PACKAGE = PACKAGE, tmp_path / "holodex_cli"
    try:
        assert _imports(pkg / "a.py") == {"holodex_cli.knn", "holodex_cli.knn.build",
                                          "holodex_cli.sim.world"}
        assert _imports(pkg / "__init__.py") == {"holodex_cli.demo", "holodex_cli.demo.a"}
    finally:
        PACKAGE = saved


BENCH = PACKAGE.parent / "bench"


def _top_level_imports(path: Path) -> set[str]:
    """Absolute modules ``path`` imports, anywhere in it (a relative import names no package)."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            found.add(node.module)
    return found


def test_bench_does_not_import_from_tests():
    scripts = sorted(BENCH.glob("*.py"))
    assert scripts, f"no scripts under {BENCH}"
    bad = sorted(f"{p.name} -> {m}" for p in scripts for m in _top_level_imports(p)
                 if m == "tests" or m.startswith("tests."))
    assert not bad, "bench/ imports from tests/ (give bench its own helper, e.g. bench/_fixtures.py):\n" + \
        "\n".join(bad)


def test_the_bench_checker_sees_function_local_imports(tmp_path):
    script = tmp_path / "bench_x.py"
    script.write_text("import os\n\ndef f():\n    from tests.synthetic import make_dataset\n"
                      "    import tests.io.recordings\n")
    assert _top_level_imports(script) == {"os", "tests.synthetic", "tests.io.recordings"}
