"""How a Derivation and a ControlAffineSystem show themselves in Jupyter/IPython, as sympy
objects do: ``_repr_html_`` (a compact table, formulas in MathML), ``_repr_latex_`` and a short
``repr``.  The classes' methods are thin calls into this module.

A notebook cell should stay light: an expression above :data:`NOTEBOOK_LIMIT` operations is
summarised by its size (``dobc_sym.report(design, "html")`` shows it over common subexpressions).
"""
from __future__ import annotations

import sympy as sp
from markupsafe import Markup, escape

from ..symbolic.graph import Graph
from .math import Printer, printer_for

#: a notebook shows an expression in full up to this many operations (as a tree)
NOTEBOOK_LIMIT = 2_000

_STYLE = ("<style>.dobc-sym td,.dobc-sym th{text-align:left;vertical-align:middle;"
          "padding:2px 8px}.dobc-sym .ref{color:#666}</style>")


def _rows_derivation(d) -> list[tuple[str, str, str, object]]:
    """(LaTeX name, plain name, the paper's reference, value) of each quantity shown."""
    rows = [(r"\rho", "ρ", "Assumption 1", sp.Integer(d.relative_degree)),
            (r"L_f^{\rho-1} h", "L_f^(ρ−1) h", "eqs. 5, 6", d.output_derivative),
            (r"n(x)", "n(x)", "Assumption 1", d.n),
            (r"n_0", "n0", d.n0_method, d.n0),
            (r"p_0", "p0", d.p0_source, d.p0),
            (r"p(x)", "p(x)", "eq. 6", d.p),
            (r"l(x)", "l(x)", "eq. 5", d.l),
            (r"\dot z", "ż", "eq. 3", d.z_dot),
            (r"\hat w", "ŵ", "eq. 3", d.w_hat)]
    if d.g0 is not None:
        rows.append((r"g_0", "g0", "eq. 11", d.g0))
    if d.beta is not None:
        rows.append((r"\beta", "β", "Theorem 3" if d.beta_kind == "matched" else d.beta_kind,
                     d.beta))
    if d.control is not None:
        rows.append((r"u", "u = α + βŵ", "eq. 8", d.control))
    if d.estimation_error_bound is not None:
        rows.append((r"|w - \hat w| \le", "bound on |w − ŵ|", "eq. 7", d.estimation_error_bound))
    return rows


def _rows_system(s) -> list[tuple[str, str, str, object]]:
    rows = [(r"x", "x", "states", sp.ImmutableMatrix(list(s.states))),
            (r"f(x)", "f(x)", "eq. 1", sp.ImmutableMatrix(list(s.f))),
            (r"g_1(x)", "g1(x)", "eq. 1", sp.ImmutableMatrix(list(s.g1))),
            (r"g_2(x)", "g2(x)", "eq. 1", sp.ImmutableMatrix(list(s.g2))),
            (r"h(x)", "h(x)", "eq. 1", s.h)]
    rows += [(sp.latex(p), p.name, "parameter", v) for p, v in s.parameters.items()]
    return rows


def _too_large(graph: Graph, e) -> int | None:
    ops = sum(graph.tree_ops(x) for x in (e if isinstance(e, sp.MatrixBase) else [e]))
    return ops if ops > NOTEBOOK_LIMIT else None


def _html(title: str, rows, printer: Printer) -> str:
    graph = Graph()
    body = []
    for _, name, ref, value in rows:
        ops = _too_large(graph, value)
        shown = (escape(f"({ops} operations: dobc_sym.report(design, 'html') shows it)")
                 if ops else Markup(printer.mathml(value)))
        body.append(Markup("<tr><th>{}</th><td>{}</td><td class=\"ref\">{}</td></tr>").format(
            name, shown, ref))
    return str(Markup('{}<table class="dobc-sym"><caption>{}</caption>{}</table>').format(
        Markup(_STYLE), title, Markup("").join(body)))


def _latex(rows, printer: Printer) -> str:
    graph = Graph()
    lines = []
    for tex, _, _, value in rows:
        ops = _too_large(graph, value)
        shown = rf"\text{{({ops} operations)}}" if ops else printer.latex(value)
        lines.append(f"{tex} &= {shown}" if not tex.endswith(r"\le") else f"{tex} & {shown}")
    return "$$\\begin{aligned}" + r" \\ ".join(lines) + r"\end{aligned}$$"


def derivation_repr(d) -> str:
    """One short line: the name, ρ, n0, p0 and whether the disturbance is matched."""
    return (f"Derivation(name={d.name!r}, rho={d.relative_degree}, n0={sp.sstr(d.n0)}, "
            f"p0={sp.sstr(d.p0)}, matched={d.matched})")


def derivation_html(d) -> str:
    return _html(f"DOBC design {d.name} (Chen & Guo 2004)", _rows_derivation(d), printer_for(d))


def derivation_latex(d) -> str:
    return _latex(_rows_derivation(d), printer_for(d))


def system_html(s) -> str:
    return _html(f"{s.name}: ẋ = f(x) + g1(x)·{s.input.name} + g2(x)·{s.disturbance.name}, "
                 "y = h(x)", _rows_system(s), Printer())


def system_latex(s) -> str:
    return _latex(_rows_system(s), Printer())
