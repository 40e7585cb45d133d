"""The import layering of workbench/, losses/ and models/, read from the source with ast.

Every module's imports, at module level and inside functions (an import under
``if TYPE_CHECKING:`` is for annotations only and is left out), make one graph. Three rules:

(a) no cycle among module-level imports;
(b) no import inside a function that hides a cycle: the imported module must not import the
    importing one, directly or through others (any import counts), so that moving the import to
    the top would still work; a lazy import is for speed or an optional dependency, never to
    dodge a cycle;
(c) no upward import: each module has a layer (:data:`LAYERS`), and a module imports only from
    its own layer or lower ones.

Importing ``a.b.c`` runs ``a/__init__`` and ``a/b/__init__`` too, so those count as imported.
Calls of ``importlib.import_module`` with a computed name (the CLI's subcommand registry,
``losses.__init__``'s lazy public names) are not edges; libraries outside the three packages
(open3d, rerun, viser, torch) are not modules of the graph, whether imported lazily or not.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("workbench", "losses", "models")

LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    (
        "base",
        (
            "workbench",  # the package's __init__ (its version)
            "workbench.errors",
            "workbench.atomic",
            "workbench.locks",
            "workbench.children",
            "workbench.interrupts",
            "workbench.memo",
            "workbench.machine",
            "workbench.cli_types",
            "workbench.config_files",
            "workbench.named_paths",
            "workbench.output_paths",
            "workbench.net_options",
            "workbench.geometry",
            "workbench.geometry_np",
        ),
    ),
    (
        "compute kernels",  # pure numpy / OpenCV on arrays: no data, cache or file code
        ("workbench.flow_kernels", "workbench.fivepoint_kernels", "workbench.depth_metrics"),
    ),
    ("data", ("workbench.data.*",)),
    ("cache writers", ("workbench.fivepoint", "workbench.dense_flow", "workbench.essentials")),
    ("losses and models", ("losses.*", "models.*")),
    ("training and diagnostics", ("workbench.training.*", "workbench.diagnostics.*", "workbench.inference")),
    ("evaluation and recording", ("workbench.evaluation.*", "workbench.recording.*")),
    ("app", ("workbench.app.*",)),
    (
        "commands",
        (
            "workbench.commands.*",
            "workbench.cli",
            "workbench.__main__",
            "workbench.demo",
            "workbench.api",  # the Python face over the commands' runs
            "workbench.study.*",
        ),
    ),
)
"""Lowest first. An entry names one module, or with ``.*`` a package and every module in it; a
new module outside those packages is placed here by name."""

UPWARD_ALLOWED: dict[tuple[str, str], str] = {
    # (importer, imported): what should change so that the entry can go.
}
"""Upward imports that the tree still has, each with the change that removes it."""

HIDDEN_CYCLE_ALLOWED: dict[tuple[str, str], str] = {
    # (importer, imported): what should change so that the entry can go. (The CLI's subcommand
    # registry imports by computed name, which is not an edge here, so it needs no entry.)
}


@dataclass(frozen=True)
class Import:
    importer: str
    imported: str
    line: int
    in_function: bool


@dataclass(frozen=True)
class Tree:
    """The modules of some packages under `root` and their imports."""

    root: Path
    modules: dict[str, Path]
    imports: list[Import]

    def where(self, i: Import) -> str:
        return f"{self.modules[i.importer].relative_to(self.root)}:{i.line}"


def _is_type_checking(node: ast.If) -> bool:
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (
        isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING"
    )


def _resolved(name: str, importer: str, modules: dict[str, Path]) -> list[str]:
    """The modules of the graph that importing `name` runs: the longest known module prefix of
    `name` and the packages above it (those above the importer itself are running already)."""
    parts = name.split(".")
    for n in range(len(parts), 0, -1):
        if ".".join(parts[:n]) in modules:
            break
    else:
        return []
    out = []
    for k in range(1, n + 1):
        m = ".".join(parts[:k])
        if m == importer or (k < n and importer.startswith(m + ".")):
            continue
        out.append(m)
    return out


def _names(node: ast.AST, importer: str, is_package: bool, modules: dict[str, Path]) -> list[str]:
    """The dotted names an import statement (or an importlib.import_module("literal") call) loads."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    if isinstance(node, ast.ImportFrom):
        base = node.module or ""
        if node.level:
            pkg = importer.split(".") if is_package else importer.split(".")[:-1]
            pkg = pkg[: len(pkg) - (node.level - 1)]
            base = ".".join(pkg + ([base] if base else []))
        return [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base for a in node.names]
    if (
        isinstance(node, ast.Call)
        and isinstance(node.func, ast.Attribute)
        and node.func.attr == "import_module"
        and node.args
        and isinstance(node.args[0], ast.Constant)
        and isinstance(node.args[0].value, str)
    ):
        return [node.args[0].value]
    return []


def _imports_of(module: str, modules: dict[str, Path]) -> Iterator[Import]:
    path = modules[module]
    tree = ast.parse(path.read_text(), str(path))
    is_package = path.name == "__init__.py"

    def walk(node: ast.AST, in_function: bool) -> Iterator[Import]:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child):
                for sub in child.orelse:  # the else branch runs
                    yield from walk(sub, in_function)
                continue
            for name in _names(child, module, is_package, modules):
                for target in _resolved(name, module, modules):
                    yield Import(module, target, child.lineno, in_function)
            inner = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            yield from walk(child, inner)

    yield from walk(tree, False)


def scan(root: Path, packages: tuple[str, ...]) -> Tree:
    """Parse every module of `packages` under `root`."""
    modules = {}
    for pkg in packages:
        for path in sorted((root / pkg).rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            modules[".".join(parts)] = path
    return Tree(root, modules, [i for m in modules for i in _imports_of(m, modules)])


def layer_of(module: str, layers=LAYERS) -> int | None:
    for index, (_, entries) in enumerate(layers):
        for e in entries:
            if module == e.removesuffix(".*") or (e.endswith(".*") and module.startswith(e[:-1])):
                return index
    return None


def _graph(tree: Tree, edges) -> dict[str, set[str]]:
    g: dict[str, set[str]] = {m: set() for m in tree.modules}
    for i in edges:
        g[i.importer].add(i.imported)
    return g


def _path(g: dict[str, set[str]], start: str, goal: str) -> list[str] | None:
    """A shortest import chain start -> ... -> goal, or None."""
    prev: dict[str, str | None] = {start: None}
    frontier = [start]
    while frontier:
        nxt = []
        for m in frontier:
            for t in sorted(g[m]):
                if t not in prev:
                    prev[t] = m
                    if t == goal:
                        chain = [t]
                        while prev[chain[-1]] is not None:
                            chain.append(prev[chain[-1]])
                        return chain[::-1]
                    nxt.append(t)
        frontier = nxt
    return None


def module_level_cycles(tree: Tree) -> list[str]:
    """(a): each module-level import that closes a cycle of module-level imports, as its chain."""
    g = _graph(tree, (i for i in tree.imports if not i.in_function))
    out = set()
    for i in tree.imports:
        if not i.in_function and (back := _path(g, i.imported, i.importer)):
            out.add(f"{tree.where(i)}: " + " -> ".join([i.importer, *back]))
    return sorted(out)


def hidden_cycles(tree: Tree, allowed=frozenset()) -> list[str]:
    """(b): each function-level import whose module imports the importer back (any import)."""
    g = _graph(tree, tree.imports)
    out = set()
    for i in tree.imports:
        if i.in_function and (i.importer, i.imported) not in allowed:
            if back := _path(g, i.imported, i.importer):
                out.add(f"{tree.where(i)}: " + " -> ".join([i.importer, *back]))
    return sorted(out)


def upward_imports(tree: Tree, layers=LAYERS, allowed=frozenset()) -> list[str]:
    """(c): each import of a module of a higher layer than the importer's."""
    out = set()
    for i in tree.imports:
        lo, hi = layer_of(i.importer, layers), layer_of(i.imported, layers)
        if lo is None or hi is None or hi <= lo or (i.importer, i.imported) in allowed:
            continue
        out.add(f"{tree.where(i)}: {i.importer} ({layers[lo][0]}) imports {i.imported} ({layers[hi][0]})")
    return sorted(out)


TREE = scan(ROOT, PACKAGES)


def test_the_scan_sees_the_tree():
    """The graph is not empty by accident: known imports are found, lazily or not."""
    top = {(i.importer, i.imported) for i in TREE.imports if not i.in_function}
    lazy = {(i.importer, i.imported) for i in TREE.imports if i.in_function}
    assert ("losses.epipolar", "workbench.geometry") in top
    assert ("workbench.data.dataset", "workbench.flow_kernels") in top
    assert ("workbench.commands.flow", "workbench.dense_flow") in lazy
    assert ("workbench.diagnostics.maps", "workbench.diagnostics") not in top  # its own package
    assert len(TREE.modules) > 100


def test_every_module_has_a_layer():
    missing = [m for m in TREE.modules if layer_of(m) is None]
    assert not missing, f"give these modules a row of LAYERS: {missing}"


def test_no_cycle_among_module_level_imports():
    found = module_level_cycles(TREE)
    assert not found, "module-level import cycles:\n" + "\n".join(found)


def test_no_function_level_import_hides_a_cycle():
    found = hidden_cycles(TREE, frozenset(HIDDEN_CYCLE_ALLOWED))
    assert not found, "imports inside functions that dodge a cycle (fix the layering):\n" + "\n".join(found)


def test_no_upward_import():
    found = upward_imports(TREE, allowed=frozenset(UPWARD_ALLOWED))
    assert not found, "imports from a higher layer:\n" + "\n".join(found)


def test_allow_list_entries_are_still_needed():
    """An allow-list entry whose import is gone is removed with it."""
    edges = {(i.importer, i.imported) for i in TREE.imports}
    stale = [e for e in [*UPWARD_ALLOWED, *HIDDEN_CYCLE_ALLOWED] if e not in edges]
    assert not stale, f"no longer imported, remove from the allow-lists: {stale}"


def _write(root: Path, files: dict[str, str]) -> None:
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)


class TestTheChecksOnATinyTree:
    """Each rule finds what it is for in a package written to tmp_path, and nothing else."""

    LAYERS = (("low", ("pkg.low.*",)), ("high", ("pkg", "pkg.high")))

    def test_a_module_level_cycle(self, tmp_path):
        _write(
            tmp_path, {"pkg/__init__.py": "", "pkg/a.py": "import pkg.b\n", "pkg/b.py": "from pkg import a\n"}
        )
        tree = scan(tmp_path, ("pkg",))
        assert module_level_cycles(tree) == [
            "pkg/a.py:1: pkg.a -> pkg.b -> pkg.a",
            "pkg/b.py:1: pkg.b -> pkg.a -> pkg.b",
        ]
        assert hidden_cycles(tree) == []

    def test_a_cycle_hidden_in_a_function_and_the_allow_list(self, tmp_path):
        _write(
            tmp_path,
            {
                "pkg/__init__.py": "",
                "pkg/a.py": "from pkg.b import f\n",
                "pkg/b.py": "def f():\n    from pkg.a import g\n",
                "pkg/c.py": "def h():\n    import pkg.a\n",  # lazy, but no cycle
            },
        )
        tree = scan(tmp_path, ("pkg",))
        assert module_level_cycles(tree) == []
        assert hidden_cycles(tree) == ["pkg/b.py:2: pkg.b -> pkg.a -> pkg.b"]
        assert hidden_cycles(tree, frozenset({("pkg.b", "pkg.a")})) == []

    def test_an_upward_import_a_relative_one_and_type_checking(self, tmp_path):
        _write(
            tmp_path,
            {
                "pkg/__init__.py": "",
                "pkg/low/__init__.py": "",
                "pkg/low/x.py": (
                    "from typing import TYPE_CHECKING\n"
                    "if TYPE_CHECKING:\n"
                    "    from pkg.high import y\n"
                    "def f():\n"
                    "    from ..high import y\n"
                ),
                "pkg/high.py": "from pkg.low import x\n",
            },
        )
        tree = scan(tmp_path, ("pkg",))
        # only the function's import: the TYPE_CHECKING one is for annotations, and the package
        # above the importer (pkg) is running already
        assert upward_imports(tree, self.LAYERS) == [
            "pkg/low/x.py:5: pkg.low.x (low) imports pkg.high (high)"
        ]
        assert upward_imports(tree, self.LAYERS, frozenset({("pkg.low.x", "pkg.high")})) == []

    def test_layer_entries_by_name_and_by_package(self):
        assert layer_of("pkg.low", self.LAYERS) == 0
        assert layer_of("pkg.low.deep.x", self.LAYERS) == 0
        assert layer_of("pkg.high", self.LAYERS) == 1
        assert layer_of("pkg.highest", self.LAYERS) is None  # a name, not a prefix
        assert layer_of("pkg.other", self.LAYERS) is None
