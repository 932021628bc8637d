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
from . import names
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
    return rows + _law_rows(d, (r"g_0", "g0"), d.control,
                            (r"|w - \hat w| \le", "bound on |w − ŵ|", "eq. 7"))


def _law_rows(d, g0: tuple, control, bound: tuple) -> list:
    """g0 (named ``g0``), β, the law ``control`` and the bound (named ``bound``) where the design
    has them."""
    rows = []
    if d.g0 is not None:
        rows.append((*g0, "eq. 11", d.g0))
    if d.beta is not None:
        rows.append((r"\beta", "β", "Theorem 3" if d.beta_kind == "matched" else d.beta_kind,
                     d.beta))
    if d.control is not None:
        rows.append((r"u", "u = α + βŵ", "eq. 8", control))
    if d.estimation_error_bound is not None:
        rows.append((*bound, d.estimation_error_bound))
    return rows


def _rows_vector_derivation(d) -> list[tuple[str, str, str, object]]:
    """The rows of a vector design (issue #14), kept short: ρ_j and φ_j, D, P0, the rates, p and
    ŵ (ż, one long formula per output, is in the report), matching and the law."""
    column = sp.ImmutableMatrix
    exact = d.lambda0_method.startswith("exact")
    rows = [(r"\rho", "ρ (per output)", "Assumption 1",
             column([list(d.relative_degree)])),
            (r"\varphi(x)", "φ = L_f^(ρ_j−1) h_j", "eqs. 5, 6", column(d.output_derivative)),
            (r"D(x)", "D(x)", "decoupling matrix", d.n),
            (r"P_0", "P0", "designed from the bandwidth" if d.system.bandwidth is not None
             else "given", d.p0),
            (r"\lambda_0", "λ0", "exact" if exact else "certified over the domain",
             d.lambda0),
            (r"\nu", "ν ≥ max ‖P0 D‖₂", "the fastest rate", d.rate_max),
            (r"p(x)", "p(x) = P0 φ", "eq. 6", column(d.p)),
            (r"\hat w", "ŵ = z + p", "eq. 3", column(d.w_hat))]
    control = None if d.control is None else column(list(d.control))
    return rows + _law_rows(d, (r"G_0", "G0"), control,
                            (r"\|w - \hat w\|_2 \le", "bound on ‖w − ŵ‖₂", "wd/λ0"))


def _rows_system(s) -> list[tuple[str, str, str, object]]:
    """x (u, w of a vector model), f, g1 (n×m), g2 (n×q), h (q outputs) and the parameters."""
    column = sp.ImmutableMatrix
    rows = [(r"x", "x", "states", column(list(s.states)))]
    if s.is_vector:
        rows += [(r"u", "u", "inputs", column(list(s.inputs))),
                 (r"w", "w", "disturbances", column(list(s.disturbances)))]
    rows += [(r"f(x)", "f(x)", "eq. 1", column(list(s.f))),
             (r"g_1(x)", "g1(x)", "eq. 1", column(s.g1)),
             (r"g_2(x)", "g2(x)", "eq. 1", column(s.g2)),
             (r"h(x)", "h(x)", "eq. 1", column(list(s.h)) if s.is_vector else s.h)]
    rows += [(names.latex(p.name), p.name, "parameter", v) for p, v in s.parameters.items()]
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


def _rows(d) -> list:
    if getattr(d, "exosystem", None) is not None:       # #22
        from .exo_section import notebook_rows
        control = None if d.control is None else sp.ImmutableMatrix(
            list(d.control) if isinstance(d.control, tuple) else [d.control])
        return notebook_rows(d) + _law_rows(d, (r"g_0", "g0"), control, (
            r"\|w - \hat w\|_2 \le", "bound on ‖w − ŵ‖₂", "‖C‖·√κ(P)·wd/λ0"))
    return _rows_vector_derivation(d) if d.system.is_vector else _rows_derivation(d)


def derivation_html(d) -> str:
    """A Derivation's, or a VectorDerivation's, table."""
    return _html(f"DOBC design {d.name} (Chen & Guo 2004)", _rows(d), printer_for(d))


def derivation_latex(d) -> str:
    return _latex(_rows(d), printer_for(d))


def system_html(s) -> str:
    u, w = ("u", "w") if s.is_vector else (s.input.name, s.disturbance.name)
    signals = (f"u = ({', '.join(v.name for v in s.inputs)}), "
               f"w = ({', '.join(v.name for v in s.disturbances)}), " if s.is_vector else "")
    return _html(f"{s.name}: ẋ = f(x) + g1(x)·{u} + g2(x)·{w}, {signals}y = h(x)",
                 _rows_system(s), Printer())


def system_latex(s) -> str:
    return _latex(_rows_system(s), Printer())
