"""The package's layers: every import in src (function-local ones too) points down.

A module may import modules of a lower layer, or of its own layer when the module graph stays
acyclic; never a higher layer, never another module's private name (``_x``). The layers, from
the bottom (issue 28): base utilities (files, signals) -> kernels -> rod -> equilibria at given
controls -> paths -> analysis of a state -> studies -> paper, plots -> command line.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"

# bottom first; a module belongs to the longest prefix listed
LAYERS: tuple[tuple[str, ...], ...] = (
    ("valrod._lazy", "valrod.io", "valrod.interrupts"),
    ("valrod.kernels",),
    ("valrod.rod",),
    ("valrod.equilibrium",),
    ("valrod.paths",),
    ("valrod.analysis", "valrod.stability", "valrod.geometry.topology", "valrod.geometry.contact"),
    ("valrod.studies", "valrod.geometry"),
    ("valrod.paper", "valrod.plots"),
    ("valrod.cli", "valrod._entry", "valrod.__main__"),
)


def module_names(src: Path) -> dict[str, Path]:
    """Dotted module name -> file, for every module under src (packages by their __init__)."""
    out = {}
    for path in sorted(src.rglob("*.py")):
        parts = list(path.relative_to(src).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def imports_of(name: str, path: Path, modules: dict[str, Path]) -> Iterator[tuple[int, str, str]]:
    """(line, imported module, imported name or "") of every valrod import in the module,
    at any depth (function-local, under TYPE_CHECKING)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == "valrod":
                    yield node.lineno, _owner(alias.name, modules), ""
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                head = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(head + ([base] if base else []))
            if base.split(".")[0] != "valrod":
                continue
            for alias in node.names:
                full = f"{base}.{alias.name}"
                if full in modules:
                    yield node.lineno, full, ""
                else:
                    yield node.lineno, _owner(base, modules), alias.name


def _owner(dotted: str, modules: dict[str, Path]) -> str:
    while dotted not in modules and "." in dotted:
        dotted = dotted.rpartition(".")[0]
    return dotted


def layer_of(module: str) -> int:
    """The index in LAYERS of the longest prefix that names the module (ValueError if none)."""
    best, rank = -1, -1
    for i, prefixes in enumerate(LAYERS):
        for p in prefixes:
            if (module == p or module.startswith(p + ".")) and len(p) > best:
                best, rank = len(p), i
    if rank < 0:
        raise ValueError(f"{module} is in no layer of tests/test_layers.py")
    return rank


def is_private(target: str, attr: str, importer: str) -> bool:
    """Whether the import reaches a private name: ``_x`` of another module, or a private
    module ``a._m`` from outside its package ``a``."""
    if attr.startswith("_") and not attr.startswith("__"):
        return True
    package, _, last = target.rpartition(".")
    return last.startswith("_") and not last.startswith("__") and not importer.startswith(package + ".")


def violations(src: Path) -> list[str]:
    """Every import that points up, into a private name, or into the package root."""
    modules = module_names(src)
    found = []
    for name, path in modules.items():
        if name == "valrod":
            continue
        for line, target, attr in imports_of(name, path, modules):
            where = f"{path.relative_to(src)}:{line}"
            if target == "valrod":
                if attr != "__version__":
                    found.append(f"{where}: imports the package root ({attr or 'valrod'})")
            elif is_private(target, attr, name):
                found.append(f"{where}: imports a private name {target}{'.' + attr if attr else ''}")
            elif layer_of(target) > layer_of(name):
                found.append(f"{where}: {name} (layer {layer_of(name)}) imports {target} "
                             f"(layer {layer_of(target)})")
    return list(dict.fromkeys(found))  # one line per import statement and target


def cycles(src: Path) -> list[list[str]]:
    """The module graph's strongly connected components with more than one module."""
    modules = module_names(src)
    graph = {n: {t for _, t, _ in imports_of(n, p, modules) if t != n and t != "valrod"}
             for n, p in modules.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def _fake_src(root: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        path = root / "valrod" / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return root


def test_the_checks_find_an_upward_import_a_private_name_and_a_cycle(tmp_path: Path) -> None:
    src = _fake_src(tmp_path, {
        "__init__.py": "",
        "kernels/__init__.py": "",
        "kernels/integrate.py": "def f():\n    from valrod.studies import sweeps\n",
        "rod/__init__.py": "",
        "rod/problem.py": "from valrod.kernels.integrate import _step\nfrom valrod import solve\n",
        "studies/__init__.py": "",
        "studies/sweeps.py": "from valrod.studies import tasks\n",
        "studies/tasks.py": "from . import sweeps\n",
    })
    found = violations(src)
    assert any("kernels/integrate.py:2" in v and "imports valrod.studies.sweeps" in v for v in found)
    assert any("rod/problem.py:1" in v and "private name valrod.kernels.integrate._step" in v for v in found)
    assert any("rod/problem.py:2" in v and "package root" in v for v in found)
    assert len(found) == 3
    assert ["valrod.studies.sweeps", "valrod.studies.tasks"] in cycles(src)


def test_every_import_points_down() -> None:
    assert violations(SRC) == []


def test_the_module_graph_has_no_cycle() -> None:
    assert cycles(SRC) == []


if __name__ == "__main__":
    print("\n".join(violations(SRC)))
    for c in cycles(SRC):
        print("cycle:", " ".join(c))
