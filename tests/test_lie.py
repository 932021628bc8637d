"""Graph Lie derivatives and exact zero tests, checked against plain sympy and by hand."""
import sympy as sp
import pytest

import dobc_sym
from dobc_sym.symbolic.graph import Graph, canonical, distinct_ops
from dobc_sym.symbolic.lie import Undecided, gradient, is_identically_zero, lie_derivative
from support.chain import chain_system

x1, x2, x3, a = sp.symbols("x1 x2 x3 a", real=True)
X = (x1, x2, x3)


def test_lie_derivative_matches_jacobian_times_vector():
    f = (x2 * sp.sin(x1), x3**3 - sp.exp(x2) / x1, sp.sqrt(x1**2 + 1) * sp.atan2(x2, x1))
    phi = sp.cos(x1 * x2) + x3**2 / (1 + x1**2) + sp.tanh(x3) * sp.log(x1)
    g = Graph()
    got = lie_derivative(phi, X, f, g)
    want = (sp.Matrix([phi]).jacobian(X) * sp.Matrix(f))[0]
    assert sp.simplify(canonical(got) - want) == 0


def test_gradient_by_hand():
    g = Graph()
    grad = gradient(x3 + sp.sin(x1) * x2, X, g)
    assert [canonical(e) for e in grad] == [sp.cos(x1) * x2, sp.sin(x1), 1]


def test_structure_gives_exact_zeros():
    # h depends on x1 only, the vector moves x2 only: the derivative is an exact zero
    g = Graph()
    assert lie_derivative(x1**2 + a, X, (sp.S.Zero, sp.S.One, sp.S.Zero), g) is sp.S.Zero


def test_chain_graph_is_small_where_the_tree_is_huge():
    d = dobc_sym.derive(chain_system(9))
    graph = Graph()
    assert d.relative_degree == 9 and d.n == 1
    assert graph.tree_ops(d.output_derivative) > 100 * distinct_ops([d.output_derivative])


def test_chain_small_n_equals_plain_sympy():
    s = chain_system(5)
    d = dobc_sym.derive(s)
    phi = s.h
    for _ in range(4):
        phi = (sp.Matrix([phi]).jacobian(s.states) * sp.Matrix(s.f))[0]
    assert sp.expand(d.output_derivative - phi) == 0


def _system(h, g2=(0, 0, 1)):
    return dobc_sym.ControlAffineSystem(states=X, f=(x2, x3, -x1), g1=(0, 0, 1), g2=g2, h=h,
                                        parameters={a: 2}, p0=1)


def test_zero_tests():
    s = _system(x1)
    g = Graph()
    assert is_identically_zero(sp.S.Zero, s, g, "0")
    assert not is_identically_zero(x1 - a * x2, s, g, "e")            # witness at a point
    assert not is_identically_zero(a - 2 + 1e-9 * x1, s, g, "e")      # tiny but not zero
    hidden = sp.Add._from_args([sp.sin(x1)**2, sp.cos(x1)**2, sp.Integer(-1)])
    assert is_identically_zero(hidden, s, g, "e")                      # by simplification
    assert is_identically_zero(a * x1 - 2 * x1, s, g, "e")            # zero at a's value
    with pytest.raises(Undecided, match="cannot decide whether e is identically zero"):
        is_identically_zero(hidden, s, g, "e", simplify=lambda e: e)


def test_relative_degree_proves_a_hidden_zero():
    # h = x1 + x3*(sin(x2)**2 + cos(x2)**2 - 1) is x1 in disguise: L_g2 h must be proven zero
    h = x1 + x3 * (sp.sin(x2)**2 + sp.cos(x2)**2 - 1)
    assert h != x1
    d = dobc_sym.derive(_system(h))
    assert d.relative_degree == 3
    assert d.n == 1      # L_g2 L_f^2 h, simplified: the disguise cancels


def test_a_function_without_a_partial_is_a_derivation_error(monkeypatch):
    # sympy has no top-level ArgumentIndexError: naming it as sp.ArgumentIndexError in the
    # except clause turned every exception reaching it (this one, or the command's budget
    # expiring there) into an AttributeError, an internal error of the command
    from dobc_sym import functions
    from sympy.core.function import ArgumentIndexError
    x = sp.Symbol("x")
    spec = functions.of(sp.sin(x))

    class NoPartial:
        def partial(self, e, i):
            raise ArgumentIndexError(e, i + 1)

    monkeypatch.setattr(functions, "of", lambda e: NoPartial() if e.func is sp.sin else None)
    with pytest.raises(dobc_sym.DerivationError, match="cannot differentiate sin"):
        lie_derivative(sp.sin(x), [x], [sp.Integer(1)], Graph())
    assert spec is not None


def test_distinct_ops_counts_equal_subexpressions_once_whatever_their_identity():
    """x*y built twice as two objects (what sympy's cache does or does not share depends on
    what the process derived before): x*y + x*y unevaluated is one Mul and one Add, 2
    operations, as when both terms are one object (it counted 3)."""
    x, y = sp.symbols("x y")
    a, b = sp.Mul._from_args((x, y)), sp.Mul._from_args((x, y))
    assert a is not b and a == b
    assert distinct_ops([sp.Add._from_args((a, b))]) == 2 == \
        distinct_ops([sp.Add._from_args((a, a))])
    assert distinct_ops([a, b]) == 1 and distinct_ops([a, x + y]) == 2


def test_the_moved_states_are_those_whose_entry_sympy_does_not_know_to_be_zero():
    """moved_states decides most entries by a point witness instead of sympy's assumptions,
    with the same answer: an entry is left out exactly when sympy knows it is zero."""
    from dobc_sym.symbolic.lie import moved_states
    zero = sp.Symbol("c", zero=True)           # declared zero: c*x1 + c is zero, sympy knows it
    k = sp.Symbol("k", integer=True)           # no witness point for it (1/8 is no integer)
    entries = [sp.S.Zero, sp.Float(0.0), x2 * sp.sin(x1) + x3, zero * x1 + zero,
               sp.floor(sp.sin(x1)**2 / 4),    # zero for every real x1, but sympy does not know
               sp.log(x1 - 5),                 # not defined at the witness point
               k * x1, -(x1**3 + x2**3 + x3**3)]
    states = sp.symbols("s0:8", real=True)
    want = {states[i] for i in (2, 4, 5, 6, 7)}
    assert moved_states(states, entries, Graph()) == want
    assert want == {s for s, v in zip(states, entries) if v.is_zero is not True}


def test_the_moved_states_agree_with_sympy_on_random_entries():
    import random
    from dobc_sym.symbolic.lie import moved_states
    rng = random.Random(25)
    zero = sp.Symbol("c", zero=True)
    atoms = [x1, x2, x3, a, zero, sp.Integer(2), sp.Rational(-1, 3)]

    def build(depth):
        if depth == 0 or rng.random() < 0.3:
            return rng.choice(atoms)
        op = rng.choice(["add", "mul", "pow", "sin", "exp", "sub"])
        l, r = build(depth - 1), build(depth - 1)
        return {"add": lambda: l + r, "mul": lambda: l * r, "pow": lambda: l ** 2,
                "sin": lambda: sp.sin(l), "exp": lambda: sp.exp(l) - 1, "sub": lambda: l - r}[op]()

    entries = [build(4) for _ in range(300)]
    states = sp.symbols("s0:300", real=True)
    got = moved_states(states, entries, Graph())
    assert got == {s for s, v in zip(states, entries) if v.is_zero is not True}
    assert 0 < len(got) < len(entries)          # both answers occur


def test_a_witnessed_entry_is_decided_without_sympys_assumptions():
    """The point witness settles x1**3 - 11 x2**3 + 3/17 (nonzero at x1 = 1/8, x2 = 5/8):
    sympy's assumptions, which took 10 ms on chain-12's -sum x_i**3, are never asked; each
    entry is decided once per graph."""
    from dobc_sym.symbolic.lie import moved_states
    v = x1**3 - 11 * x2**3 + sp.Rational(3, 17)
    g = Graph()
    assert moved_states((x1,), (v,), g) == {x1}
    assert "zero" not in v._assumptions
    assert g.nonzero[id(v)][0] is True


def test_a_graphs_symbols_are_sympys_free_symbols():
    """Graph.symbols reuses an argument's set where it holds the others' (no new set per
    node): on random expressions its answer is still sympy's free_symbols, and a product of a
    sum with one of the sum's symbols shares the sum's set."""
    import random
    rng = random.Random(3)
    atoms = [x1, x2, x3, a, sp.Integer(2)]

    def build(depth):
        if depth == 0:
            return rng.choice(atoms)
        op = rng.choice([sp.Add, sp.Mul, sp.sin])
        return sp.sin(build(depth - 1)) if op is sp.sin else op(build(depth - 1),
                                                               build(depth - 1))

    g = Graph()
    for _ in range(300):
        e = build(rng.randrange(5))
        assert g.symbols(e) == e.free_symbols
    s = g.node(sp.Add, [x1, sp.sin(x2)])
    assert g.symbols(g.node(sp.Mul, [s, x2])) is g.symbols(s) == {x1, x2}
