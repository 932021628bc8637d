"""sin(a)² + cos(a)² = 1 where a result holds the pair (issue #20 item 13): a ship's rotation.

The values asserted here were worked out by hand (in the comments)."""
import sympy as sp

import dobc_sym
from dobc_sym.cli import main
from dobc_sym.symbolic.trig import pythagorean

# 3-DOF ship: eta = (x, y, psi) in the earth frame, nu = (u, v, r) in the body frame,
# eta' = R(psi) nu, M nu' = tau - D nu + d with M = diag(m, m, Iz), D = diag(du, dv, dr)
SHIP = """\
name = "ship"
states = ["x", "y", "psi", "u", "v", "r"]
inputs = ["tX", "tY", "tN"]
disturbances = ["dX", "dY", "dN"]

[parameters]
m = 5.0
Iz = 2.0
du = 1.0
dv = 2.0
dr = 0.5

[dynamics]
f = ["u*cos(psi) - v*sin(psi)", "u*sin(psi) + v*cos(psi)", "r", "-du*u/m", "-dv*v/m", "-dr*r/Iz"]
g1 = [["0","0","0"],["0","0","0"],["0","0","0"],["1/m","0","0"],["0","1/m","0"],["0","0","1/Iz"]]
g2 = [["0","0","0"],["0","0","0"],["0","0","0"],["1/m","0","0"],["0","1/m","0"],["0","0","1/Iz"]]
h = ["x", "y", "psi"]

[observer]
P0 = [[5.0, 0.0, 0.0], [0.0, 5.0, 0.0], [0.0, 0.0, 5.0]]

[controller]
kind = "feedback_linearization"
poles = [-2, -2]
references = ["yd_1", "yd_2", "yd_3"]

[domain]
psi = [-0.5, 0.5]
u = [-2.0, 2.0]
v = [-2.0, 2.0]
r = [-1.0, 1.0]
"""


def test_a_sum_of_a_pair_loses_it_and_anything_else_is_unchanged():
    a, b, c, x = sp.symbols("a b c x")
    assert pythagorean(5 * sp.sin(a)**2 + 5 * sp.cos(a)**2) == 5
    # c x sin^3 + c x sin cos^2 = c x sin (the pair c x sin * (sin^2 + cos^2))
    assert pythagorean(c * x * sp.sin(a)**3 + c * x * sp.sin(a) * sp.cos(a)**2 + b) \
        == c * x * sp.sin(a) + b
    for kept in (b**2 * sp.cos(a)**2 + sp.sin(a)**2, 2 * sp.sin(a)**2 + sp.cos(a)**2,
                 sp.sin(a)**2 + sp.cos(b)**2, sp.sin(a) + sp.cos(a)):
        assert pythagorean(kept) is kept


def test_the_ships_computed_torque_has_no_rotation_determinant(write_model):
    # A(x) = R(psi) M^-1 for (x, y) and 1/Iz for psi, so alpha = M R^T (v - b) on (x, y).
    # Poles (-2, -2): v_j = yd_j - 4 (h_j - yd_j) - 4 h_j' (yd_j' = yd_j'' = 0 not listed).
    # R^T (x', y') = (u, v), and R^T (x'', y'')_free = (-du u/m - r v, -dv v/m + r u), so
    # alpha_1 = m (cos(psi) (v_1) + sin(psi) (v_2)) - m(-du u/m - r v)
    #         = du u + m r v - 4 m u - 4 m (x - yd_1) cos(psi) - 4 m (y - yd_2) sin(psi),
    # alpha_2 = dv v - m r u - 4 m v + 4 m (x - yd_1) sin(psi) - 4 m (y - yd_2) cos(psi),
    # alpha_3 = Iz (-4 (psi - yd_3) - 4 r) + dr r
    path = write_model(SHIP)
    d = dobc_sym.derive(dobc_sym.load_model(path))
    x, y, psi, u, v, r, m, Iz, du, dv, dr, y1, y2, y3 = sp.symbols(
        "x y psi u v r m Iz du dv dr yd_1 yd_2 yd_3", real=True)
    c, s = sp.cos(psi), sp.sin(psi)
    hand = (du * u + m * r * v - 4 * m * u - 4 * m * (x - y1) * c - 4 * m * (y - y2) * s,
            dv * v - m * r * u - 4 * m * v + 4 * m * (x - y1) * s - 4 * m * (y - y2) * c,
            Iz * (-4 * (psi - y3) - 4 * r) + dr * r)
    for got, want in zip(d.alpha, hand):
        assert sp.expand(got - want) == 0            # equal as written: no identity needed
        assert not got.has(sp.Pow(s**2 + c**2, -1))
    assert "sin(psi)**2" not in d.to_json()


def test_derive_prints_the_ships_law_without_the_identity(write_model, capsys):
    path = write_model(SHIP.replace("m = 5.0\n", "").replace("/m", "/5"))
    assert main(["derive", str(path)]) == 0
    out = capsys.readouterr().out
    assert "sin(psi)**2" not in out and "cos(psi)**2" not in out
    assert "alpha_1 (baseline)" in out and "5*r*v" in out
