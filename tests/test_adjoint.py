"""The reverse-mode gradient of a large expression (#25 item 2): symbolic/adjoint.py."""
import sympy as sp

from dobc_sym.symbolic.adjoint import reverse_gradient
from dobc_sym.symbolic.graph import Graph, canonical

x, y, z = sp.symbols("x y z", positive=True)


def test_the_reverse_gradient_is_the_derivative_by_hand():
    # f = x*y + sin(x)*y**2 + x**y + exp(z*x)
    # by hand: df/dx = y + cos(x)*y**2 + y*x**(y - 1) + z*exp(z*x)
    #          df/dy = x + 2*sin(x)*y + x**y*log(x)
    #          df/dz = x*exp(z*x)
    f = x * y + sp.sin(x) * y**2 + x**y + sp.exp(z * x)
    gx, gy, gz = (canonical(g) for g in reverse_gradient(f, (x, y, z), Graph()))
    assert sp.simplify(gx - (y + sp.cos(x) * y**2 + y * x**(y - 1) + z * sp.exp(z * x))) == 0
    assert sp.simplify(gy - (x + 2 * sp.sin(x) * y + x**y * sp.log(x))) == 0
    assert sp.simplify(gz - x * sp.exp(z * x)) == 0


def test_a_state_the_expression_does_not_hold_has_a_zero_partial():
    assert reverse_gradient(x * sp.cos(y), (x, y, z), Graph())[2] is sp.S.Zero


def test_a_shared_node_gets_the_sum_of_its_adjoints():
    # s = x + y used twice: f = s*s' (unevaluated), df/dx = 2 s = 2x + 2y, once per use of s
    g = Graph()
    s = g.node(sp.Add, [x, y])
    f = g.node(sp.Mul, [s, g.node(sp.Add, [s, sp.Integer(0)])])
    dx, dy = (sp.expand(canonical(v)) for v in reverse_gradient(f, (x, y), g))
    assert dx == 2 * x + 2 * y and dy == 2 * x + 2 * y


def test_the_matrix_product_over_the_graph_is_sympys_once_finished():
    # by hand: [[a, b], [0, c]]·[x, y]ᵀ = [a x + b y, c y]; the zero entry adds no term
    from dobc_sym.symbolic.graph import finish, matmul
    a, b, c = sp.symbols("a b c")
    g = Graph()
    out = matmul(g, sp.Matrix([[a, b], [0, c]]), sp.Matrix([x, y]))
    assert [finish(e, g) for e in out] == [a * x + b * y, c * y]
    assert out[1] is g.node(sp.Mul, [c, y])      # built on the graph, not by sympy's product
