"""Common subexpressions from the shared graph (#25 item 2): symbolic/share.py."""
import sympy as sp
from sympy import Add, Mul

from dobc_sym.design.printing import shared
from dobc_sym.symbolic.share import common_subexpressions

x, y = sp.symbols("x y")


def names():
    return sp.numbered_symbols("_s", start=1)


def test_a_subexpression_used_twice_is_named_once_before_its_uses():
    # by hand: x + y occurs in both expressions (and twice in the first), nothing else repeats
    s = x + y
    reduced, pairs = common_subexpressions([s * sp.sin(s), s**2], names())
    s1 = sp.Symbol("_s1")
    assert pairs == [(s1, x + y)]
    assert reduced == [s1 * sp.sin(s1), s1**2]


def test_equal_subexpressions_are_shared_whatever_their_identity():
    # two distinct objects x*y built unevaluated: one name (sharing never depends on identity)
    a, b = Mul._from_args((x, y)), Mul._from_args((y, x))
    assert a is not b
    reduced, pairs = common_subexpressions([Add._from_args((a, sp.cos(b)))], names())
    s1 = sp.Symbol("_s1")
    assert [p[0] for p in pairs] == [s1] and reduced[0] == s1 + sp.cos(s1)


def test_a_doubling_graph_is_printed_in_one_pass():
    # e_k = e_(k-1) + 2 e_(k-1), unevaluated: 2^k leaves as a tree, 2 nodes a level as a graph.
    # Each e_(k-1) is used twice, so levels 1..K-1 are named once each (K - 1 pairs), and
    # substituting them back gives 3^K x (the sum of 1 + 2 at each level).
    K = 200
    e = x
    for _ in range(K):
        e = Add._from_args((e, Mul._from_args((sp.Integer(2), e))))
    reduced, pairs = common_subexpressions([e], names())
    assert len(pairs) == K - 1
    assert str(pairs[0][1]) == "x + 2*x" and str(pairs[1][1]) == "_s1 + 2*_s1"
    value = reduced[0]
    for s, v in reversed(pairs):
        value = value.xreplace({s: v})
    assert sp.expand(value.subs(x, 1)) == 3**K


def test_small_expressions_are_printed_in_full():
    flat = [x + y, sp.sin(x)]
    assert shared(flat) == (flat, [])


def test_a_large_design_is_printed_over_its_graphs_shared_nodes():
    # the same doubling graph, K = 12 (4096 leaves as a tree, over the limit of 100): printing
    # names each level used twice, in order, e_1 = x + 2x first (not sympy.cse's tree search)
    e = x
    for _ in range(12):
        e = Add._from_args((e, Mul._from_args((sp.Integer(2), e))))
    reduced, pairs = shared([e, sp.sin(x)], limit=100)
    assert [str(v) for _, v in pairs[:2]] == ["x + 2*x", "_s1 + 2*_s1"] and len(pairs) == 11
    assert [str(r) for r in reduced] == ["_s11 + 2*_s11", "sin(x)"]
