"""Model files and the Python API: what a valid model gives, and the errors for broken ones."""
import sympy as sp
import pytest

import dobc_sym
from dobc_sym.errors import ModelError

BASE = """
name = "plant"
states = ["x1", "x2"]
[parameters]
a = 2.0
[dynamics]
f = ["x2", "-a*x1"]
g1 = ["0", "1"]
g2 = ["0", "1"]
h = "x1"
[observer]
p0 = 3.0
"""


def test_loads_model_with_symbols_and_values(write_model):
    s = dobc_sym.load_model(write_model(BASE))
    x1, x2 = s.states
    a = sp.Symbol("a", real=True)
    assert s.name == "plant" and [x.name for x in s.states] == ["x1", "x2"]
    assert s.f == (x2, -a * x1) and s.g1 == (0, 1) and s.h == x1
    assert dict(s.parameters) == {a: 2}   # file values are taken exactly
    assert s.input.name == "u" and s.disturbance.name == "w" and s.p0 == 3


def test_name_defaults_to_file_stem(write_model):
    s = dobc_sym.load_model(write_model(BASE.replace('name = "plant"', ""), name="my_plant.toml"))
    assert s.name == "my_plant"


def test_duffing_example_has_the_papers_values(duffing_path):
    s = dobc_sym.load_model(duffing_path)
    values = {k.name: float(v) for k, v in s.parameters.items()}
    assert values == {"m": 1, "c": 5, "f1": 100, "f3": 500000, "kt": 1, "k0": 16, "k1": 99}
    assert [r.name for r in s.references] == ["yd"]


@pytest.mark.parametrize("change, field, words", [
    (('name = "plant"', 'name = "my-plant"'), "name", "not a C identifier"),
    (('states = ["x1", "x2"]', 'states = ["x1", "x1"]'), "", "declared twice"),
    (('states = ["x1", "x2"]', 'states = []'), "states", "non-empty"),
    (('states = ["x1", "x2"]', 'states = ["x1", "sin"]'), "states[1]", "would be ambiguous"),
    (('a = 2.0', 'a = nan'), "parameters.a", "finite"),
    (('a = 2.0', 'a = inf'), "parameters.a", "finite"),
    (('a = 2.0', 'a = "2"'), "parameters.a", "must be a number"),
    (('a = 2.0', 'a = true'), "parameters.a", "must be a number"),
    (('a = 2.0', 'x1 = 2.0'), "", "declared twice"),
    (('f = ["x2", "-a*x1"]', 'f = ["x2"]'), "dynamics.f", "expected 2"),
    (('f = ["x2", "-a*x1"]', 'f = "x2"'), "dynamics.f", "list"),
    (('f = ["x2", "-a*x1"]', 'f = ["x2", "-b*x1"]'), "dynamics.f[1]", "unknown name 'b'"),
    # the input is declared: named as such, not as unknown (issue 20 item 17)
    (('f = ["x2", "-a*x1"]', 'f = ["x2", "-a*x1 + u"]'), "dynamics.f[1]",
     "'u' is the model's input, which this field may not use"),
    (('g2 = ["0", "1"]', 'g2 = ["0", "0"]'), "dynamics.g2", "does not enter"),
    (('h = "x1"', 'h = "x1.real"'), "dynamics.h", "Attribute"),
    (('h = "x1"', ''), "dynamics.h", "missing"),
    (('p0 = 3.0', 'p0 = 0.0'), "p0", "must not be zero"),
    (('p0 = 3.0', ''), "observer", "give p0"),
    (('p0 = 3.0', 'disturbance_rate = 1.0'), "observer", "give p0"),
    (('p0 = 3.0', 'p0 = 3.0\nerror_bound = 0.1'), "observer", "not both"),
    (('p0 = 3.0', 'disturbance_rate = -1.0\nerror_bound = 0.1'), "disturbance_rate", "positive"),
    (('p0 = 3.0', 'gain = 3.0'), "observer", "unknown key 'gain'"),
    (('name = "plant"', 'nme = "plant"'), "", "unknown key 'nme'"),
])
def test_broken_models_name_file_field_and_problem(write_model, change, field, words):
    path = write_model(BASE.replace(*change))
    with pytest.raises(ModelError) as err:
        dobc_sym.load_model(path)
    text = str(err.value)
    assert text.startswith(str(path) + ": ")
    assert field in text and words in text


def test_domain_and_controller_are_validated(write_model):
    ok = dobc_sym.load_model(write_model(BASE + """
[domain]
x1 = [-1.0, 2]
[controller]
references = ["r"]
alpha = "-x1 - x2 + r"
"""))
    x1 = ok.states[0]
    assert ok.domain[x1] == (-1.0, 2.0) and [r.name for r in ok.references] == ["r"]
    for extra, words in [("[domain]\nx3 = [0, 1]", "not a state"),
                         ("[domain]\nx1 = [1, 0]", "not below"),
                         ("[domain]\nx1 = [0]", "[lower, upper]"),
                         ("[controller]\nalpha = \"x1 + r\"", "unknown name 'r'"),
                         ("[controller]\nreferences = [\"r\"]", "needs alpha"),
                         ("[controller]\nreferences = [\"x1\"]\nalpha = \"x1\"", "declared twice"),
                         ("[controller]\nkind = \"magic\"\nalpha = \"x1\"", "unknown kind")]:
        with pytest.raises(ModelError, match=words.replace("[", r"\[")):
            dobc_sym.load_model(write_model(BASE + extra))


def test_not_toml_and_missing_file(write_model, tmp_path):
    with pytest.raises(ModelError, match="not valid TOML"):
        dobc_sym.load_model(write_model("states = [\n"))
    with pytest.raises(ModelError, match="cannot read"):
        dobc_sym.load_model(tmp_path / "absent.toml")
    with pytest.raises(ModelError, match="not UTF-8"):
        path = tmp_path / "bin.toml"
        path.write_bytes(b"\xff\xfe")
        dobc_sym.load_model(path)


def test_python_api_builds_the_same_system():
    x1, x2, a = sp.symbols("x1 x2 a", real=True)
    s = dobc_sym.ControlAffineSystem(states=[x1, x2], f=[x2, -a * x1], g1=[0, 1], g2=[0, 1],
                                     h=x1, parameters={a: 2.0}, p0=3)
    assert s.g2 == (0, 1) and s.p0 == 3 and list(s.parameters) == [a]
    with pytest.raises(ModelError, match="strings are not parsed"):
        dobc_sym.ControlAffineSystem(states=[x1, x2], f=["x2", 0], g1=[0, 1], g2=[0, 1], h=x1, p0=1)
    with pytest.raises(ModelError, match="unknown name"):
        dobc_sym.ControlAffineSystem(states=[x1, x2], f=[x2, -a * x1], g1=[0, 1], g2=[0, 1],
                                     h=x1, p0=1)
    with pytest.raises(ModelError, match="must not contain the input"):
        u = sp.Symbol("u", real=True)
        dobc_sym.ControlAffineSystem(states=[x1, x2], f=[x2, u], g1=[0, 1], g2=[0, 1], h=x1, p0=1)
    with pytest.raises(dataclasses_frozen_error()):
        s.h = x2


def dataclasses_frozen_error():
    import dataclasses
    return dataclasses.FrozenInstanceError


def test_commented_multiline_dynamics_keep_every_term(write_model):
    """The attack-round case: with comments on each line, z_dot still holds the spring terms."""
    from dobc_sym import derive, load_model
    path = write_model('''
        name = "duffing_commented"
        states = ["x1", "x2"]
        input = "u"
        disturbance = "w"
        [parameters]
        m = 1.0
        c = 5.0
        f1 = 100.0
        f3 = 500000.0
        [dynamics]
        f = ["x2", """
          -c*x2/m       # damping
          - f1*x1/m     # linear spring
          - f3*x1**3/m  # cubic spring
        """]
        g1 = ["0", "1/m"]
        g2 = ["0", "1/m"]
        h = "x1"
        [observer]
        p0 = 5.0
        ''')
    system = load_model(path)
    x1, x2 = system.states
    m, c, f1, f3 = {s.name: s for s in system.parameters}.values()
    assert sp.simplify(system.f[1] - (-c * x2 - f1 * x1 - f3 * x1**3) / m) == 0
    d = derive(system)
    assert d.z_dot.has(f3) and d.z_dot.has(f1)


# Issue #12 items 12, 13, 16, 17: one rule for non-finite constants, valid JSON, clear errors
@pytest.mark.parametrize("h, words", [
    ("x1**(1e300 + 0.5)", r"'x1\*\*\(1e300 \+ 0.5\)': exponent 1e\+300 is larger than 1000"),
    ("x1**10**297", r"exponent 1e\+297 is larger than 1000 in size"),
    ("exp(710)*x1", r"'exp\(710\)': the constant is not a finite double \(it overflows\)"),
    ("sinh(1000) + x1", r"'sinh\(1000\)': the constant is not a finite double"),
    ("exp(exp(10))*x1", r"'exp\(exp\(10\)\)': the constant is not a finite double"),
    ("x1 + 5" + "0" * 19000 + "*x2", r"a number with more than 4300 digits"),
])
def test_constants_that_are_not_finite_doubles(write_model, h, words):
    with pytest.raises(ModelError, match=r"dynamics\.h: .*" + words):
        dobc_sym.load_model(write_model(BASE.replace('h = "x1"', f'h = "{h}"')))


def test_a_parameter_beyond_a_double_is_refused(write_model):
    with pytest.raises(ModelError, match=r"parameters.a: value is too large \(it must be a "
                                         r"finite double"):
        dobc_sym.load_model(write_model(BASE.replace("a = 2.0", f"a = {2**1024 - 1}")))


def test_a_derived_number_beyond_a_double_is_refused_at_derive(write_model, capsys):
    # was: derive printed null for a number beyond a double and warned, generate then failed;
    # now derive refuses it with exit 2 and nothing on stdout: wd/(p0 n0) = 1e10/1e-300
    # (issue 20 item 7: tests/test_numbers.py has the other fields)
    from dobc_sym.cli import main
    path = write_model(BASE.replace("p0 = 3.0", "p0 = 1e-300\ndisturbance_rate = 1e10"))
    assert main(["derive", str(path), "--json"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and "estimation_error_bound = 1.000e+310" in err


@pytest.mark.parametrize("value", ["0.0", "-0.0", "0"])
def test_a_zero_parameter_in_a_denominator_is_named(write_model, value):
    text = BASE.replace('f = ["x2", "-a*x1"]', 'f = ["x2", "-x1/a"]').replace("a = 2.0",
                                                                            f"a = {value}")
    with pytest.raises(dobc_sym.DerivationError, match=r"dynamics.f\[1\] = -x1/a divides by a, "
                                                       r"which is 0 at the model's parameter "
                                                       r"values \(a = 0\)"):
        dobc_sym.derive(dobc_sym.load_model(write_model(text)))


def test_errors_stay_short_and_plain(write_model, capsys):
    from dobc_sym.cli import main
    long_name = "k" * 5000
    path = write_model(BASE.replace("a = 2.0", f"a = 2.0\n{long_name} = 1.0"))
    assert main(["derive", str(path)]) == 2
    err = capsys.readouterr().err
    assert len(err) < 400 and "... (5000 characters)" in err and "not a valid name" in err
    bom = write_model("\ufeff" + BASE, "bom.toml")           # a byte-order mark is accepted
    assert dobc_sym.load_model(bom).name == "plant"
    digits = write_model(BASE.replace("a = 2.0", "a = 1" + "0" * 19000), "digits.toml")
    assert main(["derive", str(digits)]) == 2
    assert capsys.readouterr().err.strip().endswith("not valid TOML (a number with more than "
                                                    "4300 digits)")


def test_a_parameter_only_the_scenario_uses_is_used(write_model):
    """The robust helper's find: a parameter used only by a [simulation] reference (r = r0 +
    sin(t)) or disturbance was warned about as unused, "a typo?"; one used nowhere still is."""
    with_k = BASE.replace("a = 2.0", "a = 2.0\nr0 = 0.5\nw0 = 0.1\nk_1 = 3.0\npid = 1.0") + """
[controller]
references = ["r"]
alpha = "a*x1 - (x1 - r) - x2"
[simulation]
t_final = 1.0
x0 = [0.0, 0.0]
references = { r = "r0 + sin(t)" }
disturbance = { expression = "w0*t" }
compare = ["baseline", "pid"]
"""
    d = dobc_sym.derive(dobc_sym.load_model(write_model(with_k)))
    assert d.warnings == tuple(f"parameter {p} is not used by f, g1, g2, h or the controller "
                               "(a typo?)" for p in ("k_1", "pid"))     # a label is no use


def test_unused_parameters_and_the_simulation_table_are_checked_by_derive(write_model, capsys):
    from dobc_sym.cli import main
    d = dobc_sym.derive(dobc_sym.load_model(write_model(BASE.replace("a = 2.0",
                                                                     "a = 2.0\nk_1 = 3.0"))))
    assert d.warnings == ("parameter k_1 is not used by f, g1, g2, h or the controller "
                          "(a typo?)",)
    broken = write_model(BASE + "[simulation]\nt_final = -1.0\n", "sim.toml")
    for cmd in (["derive", str(broken)], ["generate", str(broken), "--target", "c", "--out",
                                          str(broken.parent / "out")]):
        assert main(cmd) == 2
        assert "simulation.t_final" in capsys.readouterr().err


# Issue #13 items 2, 3, 14: the Python API takes what sympy and numpy users hand it
def test_numpy_numbers_matrices_and_arrays_are_accepted():
    import numpy as np
    from fractions import Fraction
    x1, x2, a, b = sp.symbols("x1 x2 a b", real=True)
    s = dobc_sym.ControlAffineSystem(
        states=sp.Matrix([x1, x2]), f=sp.Matrix([x2, -a * x1]), g1=np.array([0, 1]),
        g2=(0, 1), h=x1, parameters={a: np.float64(9.81), b: Fraction(1, 3)},
        p0=np.int64(3), domain={x1: np.array([-1.0, 1.0])})
    assert s.parameters == {a: sp.Rational(981, 100), b: sp.Rational(1, 3)}
    assert s.p0 == 3 and s.f == (x2, -a * x1) and s.g1 == (0, 1)
    assert s.domain == {x1: (-1.0, 1.0)}
    d = dobc_sym.derive(s)
    assert d.l == sp.Matrix([[0, d.symbols["p0"]]]) and d.l.shape == (1, 2)
    assert d.to_dict()["l"] == ["0", "p0"]                      # the JSON stays as it was


@pytest.mark.parametrize("change, words", [
    # #20 item 8: x1 is a state; the message told the user it was not
    (dict(domain={"x1": (-1, 1)}), "domain=: give the state's Symbol, not the string 'x1'"),
    (dict(domain={sp.Symbol("x3"): (-1, 1)}), "domain=: x3 is not a state"),
    (dict(domain={"x3": (-1, 1)}), "domain=: x3 is not a state"),
    (dict(f=["x2"]), r"f=: has 1 entries, expected 2"),
    (dict(alpha="x1"), "alpha=: strings are not parsed here"),
    (dict(p0=None), "p0=, bandwidth=, disturbance_rate=, error_bound=: give p0"),
    (dict(disturbance=list(sp.symbols("d1 d2"))), r"g2=: row 0 must have 2 entries"),
    (dict(g2=sp.Matrix([[0, 1], [1, 0]])), "g2=: must be a vector, not a 2x2 matrix"),
])
def test_api_errors_name_the_argument(change, words):
    x1, x2 = sp.symbols("x1 x2", real=True)
    kw = dict(states=(x1, x2), f=(x2, -x1), g1=(0, 1), g2=(0, 1), h=x1, p0=1)
    kw.update(change)
    with pytest.raises(ModelError, match=words):
        dobc_sym.ControlAffineSystem(**kw)


def test_file_errors_name_the_tables(write_model):
    with pytest.raises(ModelError, match=r"model.toml: dynamics.g2: row 0 must have 2 entries"):
        dobc_sym.load_model(write_model('disturbance = ["d1", "d2"]\n' + BASE))
    with pytest.raises(ModelError, match=r"dynamics.g2: row 0 must have 2 entries"):
        dobc_sym.load_model(write_model('disturbances = ["d1", "d2"]\n' + BASE, "m2.toml"))
    with pytest.raises(ModelError, match=r"dynamics.h: operator not allowed \(only \+ - \* / \*\*\) "
                                         r"\(a power is written \*\*, not \^\) in 'x1\^2'"):
        dobc_sym.load_model(write_model(BASE.replace('h = "x1"', 'h = "x1^2"'), "m3.toml"))


# Issue #13 item 10: p0 from a wanted convergence rate
def test_bandwidth_chooses_p0_for_a_guaranteed_rate(write_model):
    # n = 2 + cos(x1) on [-pi/2, pi/2]: n0 = 2, n_max = 3; bandwidth 10 gives p0 = 10/2 = 5, the
    # slowest rate p0 n0 = 10 and the fastest p0 n_max = 15
    d = dobc_sym.derive(dobc_sym.load_model(write_model("""
        states = ["x1", "x2"]
        [dynamics]
        f = ["x2", "-x1"]
        g1 = ["0", "1"]
        g2 = ["0", "2 + cos(x1)"]
        h = "x2"
        [observer]
        bandwidth = 10.0
        [domain]
        x1 = [-1.5707963267948966, 1.5707963267948966]
        """)))
    assert 0.999 * 2 <= d.n0 <= 2 and 3 <= d.n_max <= 1.01 * 3
    assert d.p0 == pytest.approx(10 / float(d.n0)) and d.p0 * d.n0 == pytest.approx(10)
    assert d.p0_source.startswith("chosen from bandwidth = 10: the error of eq. (10) decays at "
                                  "least at |p0| n0 = 10 1/s over the domain, at most at "
                                  "|p0| n_max = 15")
    negative = dobc_sym.ControlAffineSystem(
        states=sp.symbols("x1 x2", real=True), f=(0, 0), g1=(0, 1), g2=(0, -4), h=sp.Symbol(
            "x2", real=True), bandwidth=8)
    assert dobc_sym.derive(negative).p0 == -2                   # sign(n) λ/n0 = -8/4
    with pytest.raises(ModelError, match="give only one of p0, bandwidth and error_bound"):
        dobc_sym.ControlAffineSystem(states=sp.symbols("x1 x2", real=True), f=(0, 0), g1=(0, 1),
                                     g2=(0, 1), h=sp.Symbol("x2", real=True), p0=1, bandwidth=8)


# Issue #14's [definitions] (a pure addition for scalar models): named subexpressions, in order
DEFS = """
states = ["x1", "x2"]
[parameters]
m = 2.0
c = 0.5
[definitions]
damping = "c*x2"
accel = "(-x1 - damping)/m"
[dynamics]
f = ["x2", "accel"]
g1 = ["0", "1/m"]
g2 = ["0", "1/m"]
h = "x1"
[observer]
p0 = 3.0
"""


def test_definitions_stand_for_their_expressions(write_model):
    s = dobc_sym.load_model(write_model(DEFS))
    x1, x2 = s.states
    m, c = s.parameters
    assert s.f == (x2, (-x1 - c * x2) / m)
    assert dict(s.definitions) == {"damping": c * x2, "accel": (-x1 - c * x2) / m}
    assert dobc_sym.derive(s).warnings == ()
    spare = write_model(DEFS.replace('accel = "', 'spare = "x1**2"\naccel = "'), "spare.toml")
    assert dobc_sym.derive(dobc_sym.load_model(spare)).warnings == (
        "the definition spare is not used by any expression",)


@pytest.mark.parametrize("change, words", [
    (('damping = "c*x2"', 'damping = "c*accel"'),
     r"definitions.damping: uses the definition 'accel' before it is defined"),
    (('damping = "c*x2"', 'damping = "c*damping"'),
     r"definitions.damping: uses the definition 'damping' before it is defined"),
    (('damping = "c*x2"', 'm = "c*x2"'), r"definitions.m: the definition 'm' shadows"),
    (('damping = "c*x2"', 'sin = "c*x2"'), r"definitions.sin: definition 'sin' is the name of a function"),
    (('damping = "c*x2"', 'damping = "c*x2 + u"'),
     r"definitions.damping: 'u' is the model's input, which this field may not use"),
])
def test_broken_definitions_are_named(write_model, change, words):
    with pytest.raises(ModelError, match=words):
        dobc_sym.load_model(write_model(DEFS.replace(*change)))


def test_an_empty_coefficient_list_names_what_is_missing(write_model):
    # one [controller] validator for every shape (#21 item 2): the scalar model's empty list
    # gets the message the vector model's empty row gets, "a non-empty list of c0, c1, ..."
    text = BASE + '[controller]\nkind = "feedback_linearization"\ncoefficients = []\n'
    with pytest.raises(ModelError,
                       match=r"controller.coefficients: must be a non-empty list of coefficients"):
        dobc_sym.load_model(write_model(text))


def test_a_vector_models_empty_coefficient_row_gets_the_same_message(write_model):
    text = BASE.replace('g1 = ["0", "1"]', 'g1 = [["1", "0"], ["0", "1"]]').replace(
        'g2 = ["0", "1"]', 'g2 = [["1", "0"], ["0", "1"]]').replace(
        'h = "x1"', 'h = ["x1", "x2"]').replace("p0 = 3.0", "p0 = [[3, 0], [0, 3]]")
    text = text.replace('name = "plant"', 'name = "plant"\ninputs = ["u1", "u2"]\n'
                        'disturbances = ["w1", "w2"]')
    text += '[controller]\nkind = "feedback_linearization"\ncoefficients = [[1], []]\n'
    with pytest.raises(ModelError,
                       match=r"controller.coefficients\[1\]: must be a non-empty list of coeff"):
        dobc_sym.load_model(write_model(text))


def test_a_vector_system_survives_dataclasses_replace_and_input_beside_inputs_must_agree():
    # a validated vector system holds its signal tuples in both `input` and `inputs`: passing
    # them back (dataclasses.replace) is the same declaration, not a second one; by hand,
    # arm2_torques.toml declares inputs tau1, tau2 and disturbances d1, d2
    from dataclasses import replace
    from conftest import EXAMPLES
    s = dobc_sym.load_model(EXAMPLES / "arm2_torques.toml")
    again = replace(s, name="arm2_again")
    assert again.inputs == s.inputs and again.disturbances == s.disturbances
    assert [u.name for u in again.inputs] == ["tau1", "tau2"]
    u1, u2 = sp.symbols("u1 u2")
    x1, x2 = sp.symbols("x1 x2")
    with pytest.raises(ModelError, match="give input or inputs, not both"):
        dobc_sym.ControlAffineSystem(states=[x1, x2], f=[x2, 0], g1=[[0, 0], [1, 1]],
                                     g2=[0, 1], h=x1, p0=1, input=[u1], inputs=[u1, u2])


@pytest.mark.parametrize("entry, words", [
    # audit finding 5: these reached derive (z_dot = nan) or raised a TypeError; now the rule of
    # a model file's constants (a finite double, not below the normal range), plus real, names
    # the entry
    (sp.nan, r"f\[1\]: 'nan': the constant is not a finite double \(it is not a number\)"),
    (sp.Float("nan") * sp.Symbol("x1", real=True), r"f\[1\]: 'nan': .*not a number"),
    (sp.oo * sp.Symbol("x1", real=True), r"f\[1\]: 'oo': .*\(it overflows\)"),
    (sp.zoo, r"f\[1\]: 'zoo': the constant is not a finite double"),
    (sp.I * sp.Symbol("x1", real=True), r"f\[1\]: 'I': .*\(it is not real\)"),
    (sp.Integer(10) ** 400 * sp.Symbol("x1", real=True),
     r"f\[1\]: '1.000e\+400': the constant is not a finite double \(it overflows\)"),
    (sp.Symbol("x1", real=True) / sp.Integer(10) ** 400,
     r"f\[1\]: '1.000e-400': the constant 1.000e-400 is below the range of a normal double"),
    (sp.exp(1000) + sp.Symbol("x2", real=True), r"f\[1\]: 'exp\(1000\)': .*\(it overflows\)"),
])
def test_api_constants_that_are_not_finite_real_doubles(entry, words):
    x1, x2 = sp.symbols("x1 x2", real=True)
    with pytest.raises(ModelError, match=words):
        dobc_sym.ControlAffineSystem(states=(x1, x2), f=(x2, entry), g1=(0, 1), g2=(0, 1),
                                     h=x1, p0=1)


def test_api_a_complex_gain_is_a_model_error_not_a_type_error():
    # g2 = [0, I] raised "TypeError: Invalid comparison of non-real I" inside derive
    x1, x2 = sp.symbols("x1 x2", real=True)
    with pytest.raises(ModelError, match=r"g2\[1\]: 'I': .*\(it is not real\)"):
        dobc_sym.ControlAffineSystem(states=(x1, x2), f=(x2, -x1), g1=(0, 1), g2=(0, sp.I),
                                     h=x1, p0=3)
    # a constant that is a finite double stays as it was: sqrt(2)*exp(3) and 10**300
    s = dobc_sym.ControlAffineSystem(states=(x1, x2), f=(x2, -sp.sqrt(2) * sp.exp(3) * x1),
                                     g1=(0, 1), g2=(0, sp.Integer(10) ** 300), h=x1, p0=3)
    assert s.g2[1] == sp.Integer(10) ** 300
