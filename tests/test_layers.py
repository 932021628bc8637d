"""The package's layers, read from its import statements (module- and function-level alike):
codegen/ is the generic expression translators and knows no designs, and the stages above the
design (reporting/, sim/, the CasADi Functions, interop, plot) import one another without
cycles (#21 item 4 and the import cycles of #21)."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "dobc_sym"


def _module(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> set[str]:
    """Every dobc_sym module ``path`` imports, anywhere in it, as dotted names."""
    name = _module(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.startswith("dobc_sym"))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[:len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.startswith("dobc_sym"):
                out.add(target)
                out.update(f"{target}.{a.name}" for a in node.names)
    return out


def _graph() -> dict[str, set[str]]:
    """Module -> the dobc_sym modules it imports; a module's own parent packages (which Python
    imports before it anyway, and which ``from .. import name`` names) are not counted."""
    modules = {_module(p): p for p in PACKAGE.rglob("*.py")}
    return {m: {i for i in _imports(p) if i in modules and i != m and
                not m.startswith(i + ".")} for m, p in modules.items()}


def test_the_import_reader_sees_function_level_and_relative_imports():
    graph = _graph()
    # checked by hand in the sources: reporting/__init__ has `from . import document, render`
    # (a package-relative import of modules), reporting/document imports dobc_sym.plot inside
    # a function (`from ..plot import figure_png`), casadi_design `from .design.signals import`
    assert {"dobc_sym.reporting.document", "dobc_sym.reporting.render"} <= graph[
        "dobc_sym.reporting"]
    assert "dobc_sym.plot" in graph["dobc_sym.reporting.document"]
    assert "dobc_sym.design.signals" in graph["dobc_sym.casadi_design"]


def test_codegen_imports_nothing_of_the_design():
    graph = _graph()
    codegen = {m: deps for m, deps in graph.items() if m.startswith("dobc_sym.codegen")}
    assert codegen
    allowed = ("dobc_sym.codegen", "dobc_sym.functions", "dobc_sym.errors")
    wrong = {m: sorted(d for d in deps if not d.startswith(allowed))
             for m, deps in codegen.items()}
    assert {m: d for m, d in wrong.items() if d} == {}


def _cycles(graph: dict[str, set[str]], within: tuple[str, ...]) -> list[list[str]]:
    """The strongly connected components of more than one module among ``within``'s."""
    nodes = [m for m in graph if m.startswith(within)]
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if not w.startswith(within):
                continue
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

    for v in nodes:
        if v not in index:
            visit(v)
    return out


def test_the_cycle_finder_finds_a_cycle():
    graph = {"a.x": {"a.y"}, "a.y": {"a.x"}, "a.z": {"a.x"}}
    assert _cycles(graph, ("a.",)) == [["a.x", "a.y"]]


@pytest.mark.parametrize("area", [
    ("dobc_sym.codegen",),
    ("dobc_sym.reporting",),
    ("dobc_sym.sim", "dobc_sym.casadi_design", "dobc_sym.interop", "dobc_sym.plot"),
    # design/cache <-> derivation <-> vector was one: the cache's writer (cache_format.py)
    # imports no design class
    ("dobc_sym.design", "dobc_sym.model"),
    # the C backend's assembly and its return flags, the step strategies by kind (#21 item 5)
    ("dobc_sym.backends",),
])
def test_no_import_cycles_within_a_layer(area):
    assert _cycles(_graph(), area) == []


@pytest.mark.parametrize("package", ["sim", "codegen", "reporting", "model", "design",
                                     "backends/c", "../templates/c"])
def test_no_vector_twin_modules(package):
    """One module per stage for every shape: no ``vector`` module beside a scalar one."""
    assert sorted(p.name for p in (PACKAGE / package).glob("*vector*")) == []


#: the size limit of docs/ARCHITECTURE.md (#21): no module of the package, and no template, over
#: 500 lines
MODULE_LINES = 500


def _too_long(paths, limit: int, root: Path) -> dict[str, int]:
    """{path relative to ``root``: its number of lines} of the files of ``paths`` over ``limit``."""
    return {p.relative_to(root).as_posix(): n for p in paths
            if (n := len(p.read_text(encoding="utf-8").splitlines())) > limit}


def test_the_size_check_sees_a_long_file(tmp_path):
    (tmp_path / "long.py").write_text("x = 1\n" * 501)      # one line over
    (tmp_path / "fits.py").write_text("x = 1\n" * 500)
    assert _too_long(sorted(tmp_path.glob("*.py")), MODULE_LINES, tmp_path) == {"long.py": 501}


def test_no_module_or_template_over_500_lines():
    files = [*PACKAGE.rglob("*.py"), *(PACKAGE.parent / "templates").rglob("*.j2")]
    assert _too_long(files, MODULE_LINES, PACKAGE.parent) == {}


#: and no function over 100 lines (#21)
FUNCTION_LINES = 100


def _long_functions(paths, limit: int, root: Path) -> dict[str, int]:
    """{"path:function": its number of lines} of the functions of ``paths`` over ``limit``."""
    import ast
    out = {}
    for p in paths:
        for node in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > limit:
                    out[f"{p.relative_to(root).as_posix()}:{node.name}"] = n
    return out


def test_the_function_check_sees_a_long_function(tmp_path):
    body = "    x = 1\n" * 100                       # with the def line: 101 lines, one over
    (tmp_path / "m.py").write_text("def long():\n" + body + "\n\ndef short():\n    return 1\n")
    assert _long_functions([tmp_path / "m.py"], FUNCTION_LINES, tmp_path) == {"m.py:long": 101}


def test_no_function_over_100_lines():
    assert _long_functions(sorted(PACKAGE.rglob("*.py")), FUNCTION_LINES, PACKAGE.parent) == {}
