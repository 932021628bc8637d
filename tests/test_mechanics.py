"""Models written with sympy.physics.mechanics (#20 item 11): dynamicsymbols accepted as symbols,
and ControlAffineSystem.from_mechanics (Lagrange and Kane), checked against the two-link arm of
examples/arm2_torques.toml, whose lumped parameters are worked out by hand below."""
import re

import pytest
import sympy as sp
from sympy.physics.mechanics import (KanesMethod, LagrangesMethod, Lagrangian, Particle, Point,
                                     ReferenceFrame, RigidBody, dynamicsymbols, inertia)

import dobc_sym
from conftest import EXAMPLES, ROOT
from dobc_sym import ControlAffineSystem
from dobc_sym.errors import ModelError

ARM = EXAMPLES / "arm2_torques.toml"
m1, m2, l1, lc1, lc2, I1, I2, g = sp.symbols("m1 m2 l1 lc1 lc2 I1 I2 g", positive=True)
#: two uniform 1 kg, 1 m links (examples/arm2.toml): lc = l/2, I = m l²/12, g = 9.81
VALUES = {m1: 1, m2: 1, l1: 1, lc1: sp.Rational(1, 2), lc2: sp.Rational(1, 2),
          I1: sp.Rational(1, 12), I2: sp.Rational(1, 12), g: sp.Rational(981, 100)}


def lumped(example):
    """The file's lumped parameters in the physical ones (the standard two-link arm, by hand):
    M = [[a + 2b cos q2, d + b cos q2], [d + b cos q2, d]] with a = I1 + I2 + m1 lc1² +
    m2 (l1² + lc2²), b = m2 l1 lc2, d = I2 + m2 lc2²; gravity ga = g (m1 lc1 + m2 l1),
    gb = g m2 lc2.  At VALUES: a = 5/3, b = 1/2, d = 1/3, ga = 14.715, gb = 4.905 — the file's
    values (as doubles)."""
    p = {s.name: s for s in example.parameters}
    return {p["a"]: I1 + I2 + m1 * lc1**2 + m2 * (l1**2 + lc2**2), p["b"]: m2 * l1 * lc2,
            p["d"]: I2 + m2 * lc2**2, p["ga"]: g * (m1 * lc1 + m2 * l1), p["gb"]: g * m2 * lc2}


def arm_frames(q1, q2, q1d, q2d):
    """The arm's links as rigid bodies (angles from the horizontal, gravity along -N.y)."""
    N = ReferenceFrame("N")
    A = N.orientnew("A", "Axis", (q1, N.z))
    B = A.orientnew("B", "Axis", (q2, A.z))
    A.set_ang_vel(N, q1d * N.z)
    B.set_ang_vel(A, q2d * A.z)
    O = Point("O")
    O.set_vel(N, 0)
    C1, J = O.locatenew("C1", lc1 * A.x), O.locatenew("J", l1 * A.x)
    C2 = J.locatenew("C2", lc2 * B.x)
    C1.v2pt_theory(O, N, A)
    J.v2pt_theory(O, N, A)
    C2.v2pt_theory(J, N, B)
    bodies = [RigidBody("link1", C1, A, m1, (inertia(A, 0, 0, I1), C1)),
              RigidBody("link2", C2, B, m2, (inertia(B, 0, 0, I2), C2))]
    tau1, tau2, d1, d2 = dynamicsymbols("tau1 tau2 d1 d2")
    loads = [(C1, -m1 * g * N.y), (C2, -m2 * g * N.y),
             (A, (tau1 + d1 - tau2 - d2) * N.z), (B, (tau2 + d2) * N.z)]   # joint torques
    return N, bodies, loads


def options(q1, q2, r1, r2):
    """The example's observer and domain, keyed by the mechanics objects."""
    return dict(parameters=VALUES, p0=[[20, 0], [0, 20]], disturbance_rate=2.0,
                domain={q1: (-3.2, 3.2), q2: (-3.2, 3.2), r1: (-5, 5), r2: (-5, 5)},
                name="arm2_torques")


def lagrange_arm():
    q1, q2 = dynamicsymbols("q1 q2")
    q1d, q2d = dynamicsymbols("q1 q2", 1)
    N, bodies, loads = arm_frames(q1, q2, q1d, q2d)
    lm = LagrangesMethod(Lagrangian(N, *bodies), [q1, q2], forcelist=loads, frame=N)
    lm.form_lagranges_equations()
    return ControlAffineSystem.from_mechanics(lm, ["tau1", "tau2"], ["d1", "d2"],
                                              **options(q1, q2, q1d, q2d))


def kane_arm():
    q1, q2, u1, u2 = dynamicsymbols("q1 q2 u1 u2")
    N, bodies, loads = arm_frames(q1, q2, u1, u2)
    km = KanesMethod(N, [q1, q2], [u1, u2], kd_eqs=[q1.diff() - u1, q2.diff() - u2])
    km.kanes_equations(bodies, loads)
    tau1, tau2, d1, d2 = dynamicsymbols("tau1 tau2 d1 d2")
    return ControlAffineSystem.from_mechanics(km, [tau1, tau2], [d1, d2],
                                              **options(q1, q2, u1, u2))


@pytest.fixture(scope="module")
def example():
    return dobc_sym.derive(dobc_sym.load_model(ARM))


def same(a, b) -> bool:
    return sp.simplify(sp.trigsimp(a - b)) == 0


def assert_same_design(design, example, rates):
    """The key quantities equal the example's once its lumped parameters are the physical ones
    (so at every parameter value, VALUES included) and its rates q1d, q2d are ``rates``."""
    ex = example.system
    states = {ex.states[2]: rates[0], ex.states[3]: rates[1]}
    sub = {**lumped(ex), **states}
    assert design.relative_degree == example.relative_degree == [2, 2]
    for a, b in zip(design.n, example.n):                       # D(x) = M(q2)⁻¹
        assert same(a, b.xreplace(sub))
    for a, b in zip(design.w_hat, example.w_hat):               # p0_jk q_kd + z_j
        assert same(a, b.xreplace(sub))
    assert design.beta == example.beta == -sp.eye(2)            # G0 = I: u = α − ŵ
    assert design.control == example.control
    for a, b in zip(design.z_dot, example.z_dot):               # at VALUES: smaller to simplify
        assert same(a.xreplace(VALUES), b.xreplace(sub).xreplace(VALUES))
    # both certify min λ_min(sym(P0 D)) over the same q2 range by the same branch and bound;
    # the bounds agree to rounding (6.7961330352 for both; README: 20/λ_max(M) at q2 = 0)
    assert design.lambda0 == pytest.approx(float(example.lambda0), rel=1e-9)


def test_the_arm_from_lagranges_method_is_the_example_design(example):
    system = lagrange_arm()
    assert [s.name for s in system.states] == ["q1", "q2", "q1d", "q2d"]
    assert [s.name for s in system.inputs] == ["tau1", "tau2"]
    assert [s.name for s in system.disturbances] == ["d1", "d2"]
    assert system.g1 == system.g2                     # both torques enter through M⁻¹
    design = dobc_sym.derive(system)
    q1d, q2d = system.states[2:]
    assert_same_design(design, example, (q1d, q2d))


def test_the_arm_from_kanes_method_is_the_example_design(example):
    system = kane_arm()
    assert [s.name for s in system.states] == ["q1", "q2", "u1", "u2"]
    assert_same_design(dobc_sym.derive(system), example, system.states[2:])


def test_dynamicsymbols_are_accepted_as_states():
    """The pendulum x1' = x2, x2' = -a sin x1 + u + w, y = x1 with dynamicsymbols: the plain
    symbols' design (rho = 2, n = L_g2 L_f x1 = 1)."""
    x1, x2 = dynamicsymbols("x1 x2")
    u, w = dynamicsymbols("u w")
    a = sp.Symbol("a", real=True)
    system = ControlAffineSystem(states=[x1, x2], f=[x2, -a * sp.sin(x1)], g1=[0, 1],
                                 g2=[0, 1], h=x1, input=u, disturbance=w, parameters={a: 9.81},
                                 p0=10, domain={x1: (-1, 1)})
    X1, X2 = (sp.Symbol(n, real=True) for n in ("x1", "x2"))
    assert system.states == (X1, X2) and system.f == (X2, -a * sp.sin(X1))
    assert system.input == sp.Symbol("u", real=True) and system.domain == {X1: (-1.0, 1.0)}
    design = dobc_sym.derive(system)
    assert design.relative_degree == 2 and design.n == 1


def test_a_coordinate_rate_as_a_state_is_named_qd():
    q = dynamicsymbols("q")
    system = ControlAffineSystem(states=[q, q.diff()], f=[q.diff(), -sp.sin(q)], g1=[0, 1],
                                 g2=[0, 1], h=q, p0=10)
    assert [s.name for s in system.states] == ["q", "qd"]


def test_two_objects_named_alike_are_refused():
    q, qd = dynamicsymbols("q qd")
    with pytest.raises(ModelError, match="would both be named 'qd'"):
        ControlAffineSystem(states=[q, qd], f=[q.diff(), -q], g1=[0, 1], g2=[0, 1], h=q, p0=1)


def pendulum(torque):
    """A point mass on a rod driven at the pivot by ``torque`` (of T and w)."""
    th, T, w = dynamicsymbols("th T w")
    m, l = sp.symbols("m l", positive=True)
    N = ReferenceFrame("N")
    A = N.orientnew("A", "Axis", (th, N.z))
    O = Point("O")
    O.set_vel(N, 0)
    P = O.locatenew("P", -l * A.y)
    P.v2pt_theory(O, N, A)
    lm = LagrangesMethod(Lagrangian(N, Particle("bob", P, m)), [th], frame=N,
                         forcelist=[(P, -m * g * N.y), (A, torque(T, w) * N.z)])
    return lm, {m: 1, l: 1, g: 9.81}


def test_a_forcing_not_affine_in_the_input_is_refused():
    lm, params = pendulum(lambda T, w: sp.sin(T) + w)
    lm.form_lagranges_equations()
    with pytest.raises(ModelError, match="not affine in the inputs: its row 1 has d/dT = cos"):
        ControlAffineSystem.from_mechanics(lm, ["T"], ["w"], parameters=params, p0=1)
    lm, params = pendulum(lambda T, w: T + w * T)
    lm.form_lagranges_equations()
    with pytest.raises(ModelError, match="not affine in the inputs"):
        ControlAffineSystem.from_mechanics(lm, ["T"], ["w"], parameters=params, p0=1)


def test_unformed_equations_and_unknown_signals_are_one_line_errors():
    lm, params = pendulum(lambda T, w: T + w)
    with pytest.raises(ModelError, match="form the equations of motion first"):
        ControlAffineSystem.from_mechanics(lm, ["T"], ["w"], parameters=params, p0=1)
    lm.form_lagranges_equations()
    with pytest.raises(ModelError, match="the disturbance 'v' does not appear in the forcing"):
        ControlAffineSystem.from_mechanics(lm, ["T"], ["v"], parameters=params, p0=1)
    with pytest.raises(ModelError, match="derives f, states from the method"):
        ControlAffineSystem.from_mechanics(lm, ["T"], ["w"], parameters=params, p0=1,
                                           states=[], f=[])
    with pytest.raises(ModelError, match="expected a KanesMethod or LagrangesMethod"):
        ControlAffineSystem.from_mechanics(object(), ["T"], ["w"], parameters=params, p0=1)
    # #20 item 8: a misspelt argument was a raw TypeError from the constructor
    with pytest.raises(ModelError, match=r"from_mechanics: 'P0' is not an argument of "
                                         r"ControlAffineSystem \(its arguments: .*\bp0\b"):
        ControlAffineSystem.from_mechanics(lm, ["T"], ["w"], parameters=params, P0=1)


def test_the_readme_mechanics_example_runs(capsys):
    """th'' = -(g/l) sin th + (T + w)/(m l²): rho = 2 and n = 1/(m l²) by hand."""
    readme = (ROOT / "README.md").read_text()
    block = re.search(r"^```python\n# mechanics example\n(.*?)^```$", readme,
                      flags=re.S | re.M).group(1)
    scope = {}
    exec(compile(block, "README.md", "exec"), scope)   # the project's own README, not a model
    th, thd = (sp.Symbol(n, real=True) for n in ("th", "thd"))
    system, design = scope["system"], scope["design"]
    assert [s.name for s in system.states] == ["th", "thd"]
    m, l, g_ = (next(s for s in system.parameters if s.name == n) for n in ("m", "l", "g"))
    assert system.f == (thd, -g_ * sp.sin(th) / l)
    assert design.relative_degree == 2 and sp.simplify(design.n - 1 / (m * l**2)) == 0
