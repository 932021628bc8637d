"""Model files written back (dobc_sym.model.write): ControlAffineSystem.to_toml."""
import tomllib

import pytest
import sympy as sp
from hypothesis import given, strategies as st

import dobc_sym
from conftest import EXAMPLES
from dobc_sym.model.parse import number
from dobc_sym.model.write import exact_number, toml_string

FIELDS = ("name", "states", "input", "disturbance", "parameters", "f", "g1", "g2", "h", "p0",
          "disturbance_rate", "error_bound", "domain", "references", "alpha", "controller_kind",
          "poles", "coefficients", "equilibrium", "simulation")


def fields(system):
    """Everything that makes a system, exactly (srepr: the same sympy objects, not just equal
    values; dicts as item lists: their order is the file order)."""
    out = {}
    for k in FIELDS:
        v = getattr(system, k)
        out[k] = sp.srepr(list(v.items())) if k in ("parameters", "domain") else \
            (v if k == "simulation" else sp.srepr(v))
    return out


def reload(tmp_path, text, name="written.toml"):
    path = tmp_path / name
    path.write_text(text)
    return dobc_sym.load_model(path)


@pytest.mark.parametrize("example", ["duffing", "maglev", "arm2", "arm2_angles"])
def test_example_round_trip(tmp_path, example):
    system = dobc_sym.load_model(EXAMPLES / f"{example}.toml")
    text = system.to_toml()
    again = reload(tmp_path, text)
    assert fields(again) == fields(system)
    assert again.to_toml() == text


def test_python_system_round_trip(tmp_path):
    x1, x2, a, yd = sp.symbols("x1 x2 a yd", real=True)
    system = dobc_sym.ControlAffineSystem(
        states=[x1, x2], f=[x2, -a * sp.sin(x1) - x2 / 10], g1=[0, 1], g2=[0, 1], h=x1,
        parameters={a: 9.81}, p0=10, disturbance_rate=2, domain={x1: (-1, 1)},
        references=[yd], alpha=a * sp.sin(x1) - 4 * (x1 - yd) - 4 * x2, name="pendulum",
        simulation={"t_final": 5.0, "references": {"yd": "sin(t)"}})
    text = system.to_toml()
    # written and checked by hand against the model-file format of the README
    assert text == '''\
name = "pendulum"
states = ["x1", "x2"]
input = "u"
disturbance = "w"

[parameters]
a = 9.81

[dynamics]
f = ["x2", "-a*sin(x1) - x2/10"]
g1 = ["0", "1"]
g2 = ["0", "1"]
h = "x1"

[observer]
p0 = 10
disturbance_rate = 2

[domain]
x1 = [-1.0, 1.0]

[controller]
references = ["yd"]
alpha = "a*sin(x1) - 4*x1 - 4*x2 + 4*yd"

[simulation]
t_final = 5.0

[simulation.references]
yd = "sin(t)"
'''
    assert fields(reload(tmp_path, text)) == fields(system)


def test_feedback_linearization_round_trip(tmp_path):
    x1, x2, k = sp.symbols("x1 x2 k", real=True)
    common = dict(states=[x1, x2], f=[x2, -x1], g1=[0, 1], g2=[0, 1], h=x1, p0=2,
                  controller_kind="feedback_linearization", equilibrium=[0, sp.Rational(1, 4)])
    poles = dobc_sym.ControlAffineSystem(poles=[-3, sp.Rational(-5, 2)], **common)
    text = poles.to_toml()
    assert 'poles = [-3, "-2.5"]' in text and "equilibrium = [0, 0.25]" in text
    assert fields(reload(tmp_path, text)) == fields(poles)
    pair = dobc_sym.ControlAffineSystem(poles=["-2.5+1.5j", "-2.5-1.5j"], **common)
    assert 'poles = ["-2.5+1.5j", "-2.5-1.5j"]' in pair.to_toml()
    assert fields(reload(tmp_path, pair.to_toml(), "pair.toml")) == fields(pair)
    coeffs = dobc_sym.ControlAffineSystem(coefficients=[k, 2 * k], parameters={k: 4}, **common)
    assert 'coefficients = ["k", "2*k"]' in coeffs.to_toml()
    assert fields(reload(tmp_path, coeffs.to_toml(), "c.toml")) == fields(coeffs)


def test_numbers_read_back_exactly():
    assert exact_number(sp.Rational(1, 10), "p") == "0.1"
    assert exact_number(sp.Rational(981, 100), "p") == "9.81"
    assert exact_number(sp.Rational(1, 50000), "p") == "2e-05"
    assert exact_number(sp.Integer(-7), "p") == "-7"
    assert exact_number(sp.Integer(10) ** 30, "p") == "1" + "0" * 30
    with pytest.raises(dobc_sym.ModelError, match="p: 1/3 has no decimal"):
        exact_number(sp.Rational(1, 3), "p")
    # 20 significant digits: no double reads back as exactly this decimal
    with pytest.raises(dobc_sym.ModelError, match="no decimal"):
        exact_number(sp.Rational(12345678901234567891, 10**19), "p")
    with pytest.raises(dobc_sym.ModelError, match="sympy Float"):
        exact_number(sp.Float(0.5), "p")


@given(st.integers(-10**20, 10**20), st.integers(0, 25))
def test_written_decimals_load_as_the_same_rational(digits, places):
    value = sp.Rational(digits, 10**places)
    try:
        text = exact_number(value, "p")
    except dobc_sym.ModelError:
        return  # more digits than a double keeps: said so rather than written inexactly
    assert number(tomllib.loads(f"p = {text}")["p"], what="p") == value


def test_what_cannot_be_written_is_named():
    x1, x2 = sp.symbols("x1 x2", real=True)
    system = dobc_sym.ControlAffineSystem(states=[x1, x2], f=[x2, sp.Float(0.5) * x1], g1=[0, 1],
                                          g2=[0, 1], h=x1, p0=1)
    with pytest.raises(dobc_sym.ModelError, match=r"dynamics.f\[1\]: .*sympy Float"):
        system.to_toml()
    third = dobc_sym.ControlAffineSystem(states=[x1, x2], f=[x2, -x1], g1=[0, 1], g2=[0, 1],
                                         h=x1, p0=sp.Rational(1, 3))
    with pytest.raises(dobc_sym.ModelError, match="observer.p0: 1/3 has no decimal"):
        third.to_toml()


@pytest.mark.parametrize("text, written", [
    ('say "hi"', r'"say \"hi\""'),
    ("back\\slash", r'"back\\slash"'),
    ("line\nbreak\ttab", r'"line\nbreak\ttab"'),
    ("\x01\x7f", r'"\u0001\u007F"'),
    ("ünïcode", '"ünïcode"'),
])
def test_strings_are_escaped(text, written):
    assert toml_string(text) == written
    assert tomllib.loads(f"k = {written}")["k"] == text


@given(st.text())
def test_any_string_reads_back(text):
    assert tomllib.loads(f"k = {toml_string(text)}")["k"] == text


def test_simulation_strings_and_keys_are_escaped(tmp_path, duffing_path):
    system = dobc_sym.load_model(duffing_path)
    odd = {"t_final": 1.0, 'a "key"': 'va"lue\n', "list": [1, 2.5, "x"], "inner": {"k": True}}
    written = dobc_sym.ControlAffineSystem(**{k: getattr(system, k) for k in FIELDS
                                              if k != "simulation"}, simulation=odd)
    assert tomllib.loads(written.to_toml())["simulation"] == odd


@pytest.mark.parametrize("controller", [
    "",
    '[controller]\nkind = "feedback_linearization"\npoles = [[-8, "-2+1j", "-2-1j"], [-3]]\n',
    '[controller]\nkind = "feedback_linearization"\ncoefficients = [[6, 5, 1], ["k"]]\n',
    '[controller]\nreferences = ["r"]\nalpha = ["-x1 + r", "-k*x3"]\n'])
def test_vector_model_round_trip(tmp_path, controller):
    # inputs/disturbances lists, g1 and g2 as rows, h as a list, P0 with a parameter entry, a
    # nominal point, and each kind of vector controller (poles and coefficients per output)
    text = ('name = "two"\nstates = ["x1", "x2", "x3", "x4"]\ninputs = ["u1", "u2"]\n'
            'disturbances = ["w1", "w2"]\n[parameters]\nk = 2.5\n[definitions]\ns = "1 + x3**2"\n'
            '[dynamics]\nf = ["x2", "x3", "-x1", "-k*x4"]\n'
            'g1 = [["0", "0"], ["0", "0"], ["1", "0"], ["0", "s"]]\n'
            'g2 = [["0", "0"], ["0", "0"], ["1", "0"], ["0", "1"]]\nh = ["x1", "x4"]\n'
            '[observer]\nP0 = [[3, 0], ["k", 4]]\ndisturbance_rate = 0.5\n' + controller)
    system = reload(tmp_path, text, "vector.toml")
    written = system.to_toml()
    assert "inputs = [\"u1\", \"u2\"]" in written and "P0 = [[3, 0], [\"k\", 4]]" in written
    again = reload(tmp_path, written)
    assert fields(again) == fields(system) and again.to_toml() == written
