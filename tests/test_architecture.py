"""The architecture rules of docs/architecture.md, checked on the source.

(a) No module in ``robmpc/`` is over 800 lines (docstrings count).
(b) No import cycle among robmpc modules. Every import statement counts, at the top of a module
    or inside a function, except the function-local imports allowed by (c) (the ``.plot()``
    and ``from_casadi`` hand-offs to an optional dependency: they run on use, never at import,
    and point up by design); imports under ``if TYPE_CHECKING:`` do not count (they never
    run). The
    graph is read with :mod:`ast` and its strongly connected components are found by Tarjan's
    algorithm, written out here. An import of ``robmpc.a.b`` is an edge to ``robmpc.a.b`` only,
    not to the package ``robmpc.a`` that Python also initializes (counting those would join
    every module to ``robmpc/__init__``).
(c) Imports of robmpc modules inside functions are absent, except of the modules that pull in
    an optional or heavy dependency (see :func:`optional_modules`).
(d) Each module imports only from its own layer or the layers below (:data:`LAYERS`). The
    function-local imports allowed by (c) are exempt: they are the ``.plot()`` style hand-offs
    to an optional feature.

Run ``python -m tests.test_architecture`` from the repository root for a table of offenders.
"""

from __future__ import annotations

import ast
import functools
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "robmpc"
MAX_LINES = 800

#: The layers of docs/architecture.md: a module may import from its layer and the layers below.
#: The longest matching prefix of the module name decides (``robmpc.tubes`` covers
#: ``robmpc.tubes.linear``).
LAYERS: dict[str, int] = {
    # L0 errors, statuses, argument checks, plane geometry
    "robmpc.exceptions": 0,
    "robmpc.status": 0,
    "robmpc._validation": 0,
    "robmpc._geometry": 0,
    # L1 interval arithmetic and derivatives
    "robmpc.interval": 1,
    "robmpc.derivatives": 1,
    # L2 models
    "robmpc.models": 2,
    "robmpc.lqr": 2,
    "robmpc.models.casadi": 2,
    "robmpc.models.casadi_graph": 2,
    "robmpc.models.casadi_parameter_affine": 2,
    # L3 sets
    "robmpc.sets": 3,
    # L4 tubes and estimation (robmpc.tightening: deprecated alias of robmpc.tubes)
    "robmpc.tubes": 4,
    "robmpc.tightening": 4,
    "robmpc.estimation": 4,
    # L5 optimization programs and their solutions
    "robmpc.programs": 5,
    "robmpc.solution": 5,
    # L6 solver backends
    "robmpc.backends": 6,
    # L7 the problem statement
    "robmpc.cost": 7,
    "robmpc.ocp": 7,
    # L7 also: transcription of an OCP into programs. It reads an OCP by its attributes (robmpc.ocp
    # only under TYPE_CHECKING), and robmpc.ocp imports it for OCP.transcribe and OCP.to_cvxpy.
    "robmpc.transcription": 7,
    "robmpc.transcribe": 7,
    "robmpc.sl_transcribe": 7,
    "robmpc.cvxpy_export": 7,
    # L9 controllers (robmpc.scaling: deprecated alias of robmpc.controllers.sqp.scaling)
    "robmpc.controllers": 9,
    "robmpc.scaling": 9,
    # L10 closed loops and example plants
    "robmpc.disturbances": 10,
    "robmpc.simulate": 10,
    "robmpc.systems": 10,
    # L11 studies and benchmarking
    "robmpc.studies": 11,
    "robmpc.benchmarking": 11,
    # L12 user interfaces
    "robmpc.plotting": 12,
    "robmpc.cli": 12,
    "robmpc.__main__": 12,
    # the curated top-level namespace: nothing inside robmpc imports it
    "robmpc": 13,
}

#: Modules placed off their package's layer (none today).
LAYER_OVERRIDES: dict[str, int] = {}

#: Third-party packages that are optional extras or slow to import (cvxpy: about a second).
OPTIONAL_PACKAGES = frozenset(
    {
        "casadi",
        "matplotlib",
        "cvxpy",
        "piqp",
        "daqp",
        "proxsuite",
        "highspy",
        "quadprog",
        "scs",
        "ecos",
        "cvxopt",
        "pandas",
        "tqdm",
        "dask",
        "control",
    }
)

#: robmpc modules that may be imported inside a function although their top level does not
#: import an optional package: the plotting functions import matplotlib themselves.
EXTRA_OPTIONAL_MODULES: dict[str, str] = {"robmpc.plotting": "matplotlib (the .plot() hand-off)"}


@dataclass(frozen=True)
class Import:
    """One import of a robmpc module by another."""

    source: str
    target: str
    line: int
    local: bool  # inside a function


# ---------------------------------------------------------------------------- reading the code
def module_name(path: Path) -> str:
    """Dotted name of a file under robmpc/ (``robmpc/a/__init__.py`` -> ``robmpc.a``)."""
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def module_files() -> dict[str, Path]:
    """Every module of the package, by dotted name."""
    return {
        module_name(p): p for p in sorted(PACKAGE.rglob("*.py")) if "__pycache__" not in p.parts
    }


@functools.cache
def _parse(path: Path) -> ast.Module:
    return ast.parse(path.read_text(encoding="utf-8"), filename=str(path))


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _import_nodes(tree: ast.Module) -> list[tuple[ast.Import | ast.ImportFrom, bool]]:
    """Import statements that run, each with ``True`` when it is inside a function."""
    out: list[tuple[ast.Import | ast.ImportFrom, bool]] = []

    def visit(node: ast.AST, local: bool) -> None:
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            for stmt in node.orelse:
                visit(stmt, local)
            return
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            out.append((node, local))
            return
        inner = local or isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
        for child in ast.iter_child_nodes(node):
            visit(child, inner)

    visit(tree, False)
    return out


def _package_of(name: str, path: Path) -> str:
    return name if path.name == "__init__.py" else name.rpartition(".")[0]


def _resolve(node: ast.ImportFrom, name: str, path: Path) -> str | None:
    """Absolute module named by ``from X import ...`` (relative imports resolved)."""
    if node.level == 0:
        return node.module
    base = _package_of(name, path).split(".")
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def robmpc_imports(modules: dict[str, Path] | None = None) -> list[Import]:
    """Every import of a robmpc module by a robmpc module (``TYPE_CHECKING`` blocks skipped)."""
    modules = module_files() if modules is None else modules
    out: list[Import] = []
    for name, path in modules.items():
        for node, local in _import_nodes(_parse(path)):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                for alias in node.names:
                    # "import robmpc.a.b" binds robmpc and runs robmpc.a.b: the edge is to a.b
                    if alias.name == "robmpc" or alias.name.startswith("robmpc."):
                        targets.append(alias.name)
            else:
                mod = _resolve(node, name, path)
                if mod is None or not (mod == "robmpc" or mod.startswith("robmpc.")):
                    continue
                subs = [f"{mod}.{a.name}" for a in node.names if f"{mod}.{a.name}" in modules]
                targets += subs
                if len(subs) < len(node.names):
                    targets.append(mod)
            for target in targets:
                if target != name:
                    out.append(Import(name, target, node.lineno, local))
    return out


def optional_modules(modules: dict[str, Path] | None = None) -> dict[str, str]:
    """robmpc modules whose top level imports an optional package, with the package."""
    modules = module_files() if modules is None else modules
    out = dict(EXTRA_OPTIONAL_MODULES)
    for name, path in modules.items():
        for node, local in _import_nodes(_parse(path)):
            if local:
                continue
            if isinstance(node, ast.Import):
                roots = [a.name.split(".")[0] for a in node.names]
            else:
                roots = [node.module.split(".")[0]] if node.module and node.level == 0 else []
            hits = sorted(set(roots) & OPTIONAL_PACKAGES)
            if hits:
                out[name] = ", ".join(hits)
    return out


# ---------------------------------------------------------------------------- the four checks
def long_modules(modules: dict[str, Path] | None = None) -> list[tuple[str, int]]:
    """(module, lines) of every module over :data:`MAX_LINES` lines, longest first."""
    modules = module_files() if modules is None else modules
    sizes = [(n, len(p.read_text(encoding="utf-8").splitlines())) for n, p in modules.items()]
    return sorted(((n, k) for n, k in sizes if k > MAX_LINES), key=lambda t: -t[1])


def strongly_connected_components(graph: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's algorithm (iterative); components in reverse topological order."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    out: list[list[str]] = []
    counter = 0
    for root in sorted(graph):
        if root in index:
            continue
        work: list[tuple[str, list[str]]] = [(root, sorted(graph.get(root, ())))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, todo = work[-1]
            if todo:
                nxt = todo.pop()
                if nxt not in index:
                    index[nxt] = low[nxt] = counter
                    counter += 1
                    stack.append(nxt)
                    on_stack.add(nxt)
                    work.append((nxt, sorted(graph.get(nxt, ()))))
                elif nxt in on_stack:
                    low[node] = min(low[node], index[nxt])
                continue
            work.pop()
            if work:
                parent = work[-1][0]
                low[parent] = min(low[parent], low[node])
            if low[node] == index[node]:
                comp = []
                while True:
                    top = stack.pop()
                    on_stack.discard(top)
                    comp.append(top)
                    if top == node:
                        break
                out.append(sorted(comp))
    return out


def import_cycles(imports: list[Import] | None = None) -> list[list[str]]:
    """Every strongly connected component with more than one module (or a self-import)."""
    imports = robmpc_imports() if imports is None else imports
    allowed = optional_modules()
    graph: dict[str, set[str]] = {}
    for imp in imports:
        if imp.local and imp.target in allowed:
            continue
        graph.setdefault(imp.source, set()).add(imp.target)
        graph.setdefault(imp.target, set())
    comps = strongly_connected_components(graph)
    return sorted(
        (c for c in comps if len(c) > 1 or c[0] in graph.get(c[0], set())),
        key=lambda c: (-len(c), c),
    )


def cycle_edges(component: list[str], imports: list[Import]) -> list[Import]:
    """The imports that stay inside one component (the edges to cut)."""
    members = set(component)
    return [i for i in imports if i.source in members and i.target in members]


def local_imports(
    imports: list[Import] | None = None, allowed: dict[str, str] | None = None
) -> list[Import]:
    """Function-local imports of robmpc modules that are not optional-dependency modules."""
    imports = robmpc_imports() if imports is None else imports
    allowed = optional_modules() if allowed is None else allowed
    return [i for i in imports if i.local and i.target not in allowed]


def layer_of(name: str) -> int | None:
    """Layer of a module (:data:`LAYER_OVERRIDES`, else the longest prefix in :data:`LAYERS`)."""
    if name in LAYER_OVERRIDES:
        return LAYER_OVERRIDES[name]
    parts = name.split(".")
    for k in range(len(parts), 0, -1):
        prefix = ".".join(parts[:k])
        if prefix in LAYERS:
            return LAYERS[prefix]
    return None


def unmapped_modules(modules: dict[str, Path] | None = None) -> list[str]:
    """Modules with no layer in the table."""
    modules = module_files() if modules is None else modules
    return sorted(n for n in modules if layer_of(n) is None)


def layer_violations(
    imports: list[Import] | None = None, allowed: dict[str, str] | None = None
) -> list[tuple[Import, int, int]]:
    """(import, source layer, target layer) of every import from a higher layer."""
    imports = robmpc_imports() if imports is None else imports
    allowed = optional_modules() if allowed is None else allowed
    out = []
    for imp in imports:
        if imp.local and imp.target in allowed:
            continue
        src, dst = layer_of(imp.source), layer_of(imp.target)
        if src is not None and dst is not None and dst > src:
            out.append((imp, src, dst))
    return out


# ---------------------------------------------------------------------------- the tests
def test_no_module_over_800_lines() -> None:
    bad = long_modules()
    assert not bad, "modules over 800 lines: " + ", ".join(f"{n} ({k})" for n, k in bad)


def test_no_import_cycle() -> None:
    imports = robmpc_imports()
    cycles = import_cycles(imports)
    msg = []
    for comp in cycles:
        edges = cycle_edges(comp, imports)
        msg.append(
            f"{len(comp)} modules: {', '.join(comp)}\n    "
            + "\n    ".join(
                f"{e.source}:{e.line} -> {e.target}{' (local)' if e.local else ''}" for e in edges
            )
        )
    assert not cycles, "import cycles:\n" + "\n".join(msg)


def test_no_function_local_robmpc_imports() -> None:
    bad = local_imports()
    assert not bad, "function-local robmpc imports:\n" + "\n".join(
        f"{i.source}:{i.line} -> {i.target}" for i in bad
    )


def test_every_module_has_a_layer() -> None:
    assert not unmapped_modules(), unmapped_modules()


def test_imports_go_down_the_layers() -> None:
    bad = layer_violations()
    assert not bad, "imports from a higher layer:\n" + "\n".join(
        f"{i.source} (L{s}):{i.line} -> {i.target} (L{d})" for i, s, d in bad
    )


# the checkers themselves, on small inputs
def test_tarjan_finds_cycles_and_self_loops() -> None:
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a", "d"}, "d": set(), "e": {"e"}, "f": {"d"}}
    comps = {tuple(c) for c in strongly_connected_components(graph)}
    assert ("a", "b", "c") in comps and ("d",) in comps and ("e",) in comps
    deep = {str(k): {str(k + 1)} for k in range(5000)}  # no recursion limit
    deep["5000"] = {"0"}
    assert len(strongly_connected_components(deep)[0]) == 5001


def test_type_checking_blocks_and_local_imports_are_told_apart(tmp_path: Path) -> None:
    src = (
        "from typing import TYPE_CHECKING\n"
        "from robmpc.sets import Polytope\n"
        "if TYPE_CHECKING:\n"
        "    from robmpc.ocp import OCP\n"
        "def f():\n"
        "    from robmpc.plotting import plot_polytope\n"
        "class C:\n"
        "    import robmpc.lqr\n"
    )
    tree = ast.parse(src)
    found = [
        (getattr(n, "module", None) or n.names[0].name, local) for n, local in _import_nodes(tree)
    ]
    assert found == [
        ("typing", False),
        ("robmpc.sets", False),
        ("robmpc.plotting", True),
        ("robmpc.lqr", False),
    ]


def test_layer_table() -> None:
    assert layer_of("robmpc.tubes.linear") == 4
    assert layer_of("robmpc.controllers.sqp.iteration") == 9
    assert layer_of("robmpc.transcription.cvxpy_export") == 7
    assert layer_of("robmpc") == 13


# ---------------------------------------------------------------------------- command line
def _table(title: str, header: tuple[str, ...], rows: Sequence[tuple[object, ...]]) -> str:
    lines = [f"## {title}: {len(rows)} offender(s)"]
    if rows:
        cells = [tuple(map(str, header))] + [tuple(map(str, r)) for r in rows]
        widths = [max(len(r[k]) for r in cells) for k in range(len(header))]
        for k, r in enumerate(cells):
            lines.append("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip())
            if k == 0:
                lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines)


def main() -> int:
    """Print every offender of the four checks; exit status 1 if there is one."""
    modules = module_files()
    imports = robmpc_imports(modules)
    allowed = optional_modules(modules)
    out = []
    longs = long_modules(modules)
    out.append(_table(f"(a) modules over {MAX_LINES} lines", ("module", "lines"), longs))
    cycles = import_cycles(imports)
    rows: list[tuple[object, ...]] = []
    for k, comp in enumerate(cycles, 1):
        for e in cycle_edges(comp, imports):
            rows.append((k, f"{e.source}:{e.line}", e.target, "local" if e.local else "top"))
    out.append(
        _table(
            f"(b) import cycles ({len(cycles)} strongly connected components; their edges)",
            ("cycle", "importer:line", "imported", "where"),
            rows,
        )
    )
    locs = local_imports(imports, allowed)
    out.append(
        _table(
            "(c) function-local robmpc imports",
            ("importer:line", "imported"),
            [(f"{i.source}:{i.line}", i.target) for i in locs],
        )
    )
    unmapped = unmapped_modules(modules)
    viol = layer_violations(imports, allowed)
    out.append(
        _table(
            "(d) imports from a higher layer",
            ("importer:line", "layer", "imported", "layer", "where"),
            [
                (f"{i.source}:{i.line}", f"L{s}", i.target, f"L{d}", "local" if i.local else "top")
                for i, s, d in viol
            ]
            + [(m, "?", "(no layer in the table)", "", "") for m in unmapped],
        )
    )
    out.append(
        "allowed function-local targets (optional dependencies): "
        + ", ".join(f"{m} [{why}]" for m, why in sorted(allowed.items()))
    )
    print("\n\n".join(out))
    return int(bool(longs or cycles or locs or viol or unmapped))


if __name__ == "__main__":
    sys.exit(main())
