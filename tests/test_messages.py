"""Messages a model-file user reads (issue 20, item 17): a declared name used where its field may
not use it is named as what it is (not "unknown name"), and a malformed entry is described in
the model file's words (not "must be a sympy expression")."""
import pytest

import dobc_sym
from dobc_sym.errors import ModelError

BASE = """
name = "p"
states = ["x1", "x2"]
[parameters]
a = 2.0
{definitions}
[dynamics]
f = ["x2", "{f1}"]
g1 = ["0", "1"]
g2 = ["0", "1"]
h = {h}
[observer]
p0 = 3.0
[controller]
references = ["r"]
alpha = "-x1"
"""


def model(definitions="", f1="-a*x1", h='"x1"'):
    return BASE.format(definitions=definitions, f1=f1, h=h)


@pytest.mark.parametrize("text, field, name, role", [
    (model(h='"x1 + u"'), "dynamics.h", "u", "input"),
    (model(definitions='[definitions]\ne1 = "u*x1"'), "definitions.e1", "u", "input"),
    (model(f1="-a*x1 + w"), r"dynamics.f\[1\]", "w", "disturbance"),
    (model(f1="-a*x1*r"), r"dynamics.f\[1\]", "r", "reference"),
])
def test_a_declared_name_in_the_wrong_field_is_named(write_model, text, field, name, role):
    with pytest.raises(ModelError, match=rf"{field}: '{name}' is the model's {role}, which "
                                         r"this field may not use \(it may use the states, the "
                                         r"parameters and the definitions\)"):
        dobc_sym.load_model(write_model(text))


def test_an_input_in_a_vector_gain_is_named(write_model):
    text = """
    name = "v"
    states = ["x1", "x2", "x3", "x4"]
    inputs = ["u1", "u2"]
    disturbances = ["d1", "d2"]
    [dynamics]
    f = ["x3", "x4", "-x1", "-x2"]
    g1 = [["0", "0"], ["0", "0"], ["1", "0"], ["0", "1"]]
    g2 = [["0", "0"], ["0", "0"], ["1", "0"], ["0", "1"]]
    h = ["x1", "x2"]
    [observer]
    P0 = [["u1", "0"], ["0", "1"]]
    """
    with pytest.raises(ModelError, match=r"observer.p0\[0\]\[0\]: 'u1' is the model's input, "
                                         r"which this field may not use \(it may use the "
                                         r"parameters and the definitions over them\)"):
        dobc_sym.load_model(write_model(text))


def test_an_undeclared_name_is_still_unknown(write_model):
    with pytest.raises(ModelError, match=r"dynamics.h: unknown name 'q'"):
        dobc_sym.load_model(write_model(model(h='"x1 + q"')))


def test_a_nested_list_is_described_in_the_files_words(write_model):
    with pytest.raises(ModelError) as info:
        dobc_sym.load_model(write_model(model(h='[["x1"]]')))
    message = str(info.value)
    assert "dynamics.h[0]: must be one expression (a string in a model file" in message
    assert "not a list (one entry too deep?)" in message
