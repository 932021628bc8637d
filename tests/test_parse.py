"""The whitelist expression parser: what it builds, and everything it refuses."""
import sympy as sp
import pytest

from dobc_sym.errors import ModelError
from dobc_sym.model.parse import check_name, parse_expression

x, y, m = sp.symbols("x y m", real=True)
NAMES = {"x": x, "y": y, "m": m}


@pytest.mark.parametrize("text, expected", [
    ("x + 2*y", x + 2 * y),
    ("(-x - y)/m", (-x - y) / m),
    ("x**3 - -y", x**3 + y),
    ("+x", x),
    ("0.1*x", sp.Rational(1, 10) * x),          # decimals are exact
    ("2.5e3", sp.Integer(2500)),
    ("sin(x)*cos(y) + tan(x)", sp.sin(x) * sp.cos(y) + sp.tan(x)),
    ("exp(x) + log(y) + sqrt(m)", sp.exp(x) + sp.log(y) + sp.sqrt(m)),
    ("tanh(x) + sinh(x) + cosh(x)", sp.tanh(x) + sp.sinh(x) + sp.cosh(x)),
    ("asin(x) + acos(x) + atan(x) + atan2(y, x)",
     sp.asin(x) + sp.acos(x) + sp.atan(x) + sp.atan2(y, x)),
    ("Abs(x) + sign(y)", sp.Abs(x) + sp.sign(y)),
    ("pi*x + E", sp.pi * x + sp.E),
])
def test_builds_exact_sympy(text, expected):
    assert parse_expression(text, NAMES) == expected


def test_numbers_are_taken_exactly():
    assert parse_expression(3, NAMES) == 3
    assert parse_expression(0.5, NAMES) == sp.Rational(1, 2)
    assert parse_expression(0.1, NAMES) == sp.Rational(1, 10)


@pytest.mark.parametrize("text, words", [
    ("__import__('os').system('touch CANARY')", "not allowed"),
    ("x.__class__", "Attribute"),
    ("x[0]", "Subscript"),
    ("(lambda: 1)()", "not allowed"),
    ("[x for x in y]", "ListComp"),
    ("x if y else m", "IfExp"),
    ("x < y", "Compare"),
    ("x and y", "BoolOp"),
    ("'text'", "only real numbers"),
    ("True", "only real numbers"),
    ("1j", "only real numbers"),
    ("f'{x}'", "JoinedStr"),
    ("(a := 1)", "NamedExpr"),
    ("q + x", "unknown name 'q'"),
    ("sin(x, y)", "takes 1 argument"),
    ("atan2(x)", "takes 2 argument"),
    ("sin", "without arguments"),
    ("sin(x=1)", "keyword"),
    ("x // y", "operator not allowed"),
    ("x % y", "operator not allowed"),
    ("x @ y", "operator not allowed"),
    ("~x", "operator not allowed"),
    ("open('f')", "not allowed"),
    ("x**99999999", "exponent"),
    ("2**(10**6)", "exponent"),
    ("10**300**2", "exponent"),
    ("1/0", "division by zero"),
    ("x/(y - y)", "division by zero"),
    ("log(0)", "not defined"),
    ("sqrt(-1)", "not a real number"),
    ("acos(2)", "not a real number"),
    ("(-8)**(1/3)", "not a real number"),
    ("atan2(0, atan2(0, 0))", "not defined"),
    ("0**-1", "non-positive power"),
    ("", "empty"),
    ("x +", "not a valid expression"),
    ("x\n+y\nimport os", "not a valid expression"),
    ("x\x00", "ASCII"),
    ("x°", "ASCII"),
    ("1e999*x", "not finite"),
])
def test_refuses(text, words):
    with pytest.raises(ModelError) as err:
        parse_expression(text, NAMES)
    assert words in str(err.value)


def test_deep_nesting_and_size_are_bounded():
    with pytest.raises(ModelError, match="nested|valid"):
        parse_expression("(" * 500 + "x" + ")" * 500, NAMES)
    with pytest.raises(ModelError, match="nested"):
        parse_expression("sin(" * 150 + "x" + ")" * 150, NAMES)
    with pytest.raises(ModelError, match="terms|longer|too long"):
        parse_expression("+".join(["x"] * 6000), NAMES)


def test_nothing_runs(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for text in ["__import__('os').system('touch CANARY')",
                 "exec(\"open('CANARY','w')\")", "eval('1')",
                 "sin.__globals__['__builtins__']['open']('CANARY','w')",
                 "().__class__.__base__.__subclasses__()"]:
        with pytest.raises(ModelError):
            parse_expression(text, NAMES)
    assert not (tmp_path / "CANARY").exists()


@pytest.mark.parametrize("name, words", [
    ("sin", "function .* ambiguous"), ("atan2", "function .* ambiguous"), ("2x", "not a valid name"), ("x-y", "not a valid name"),
    ("_x", "not a valid name"), ("é", "not a valid name"), ("a" * 65, "not a valid name"),
])
def test_declared_names_are_checked(name, words):
    with pytest.raises(ModelError, match=words):
        check_name(name, what="state")


def test_long_sums_are_not_nesting():
    expr = parse_expression(" + ".join(f"{k}*x**{k}" for k in range(1, 400)), NAMES)
    assert expr == sum(k * x**k for k in range(1, 400))
    assert parse_expression("x*y/m/2*3", NAMES) == sp.Rational(3, 2) * x * y / m
    assert parse_expression("x\n + y", NAMES) == x + y      # TOML multi-line strings


# A '#' in a multi-line TOML string is a comment to the end of its line, as in Python inside
# parentheses: it never swallows the lines after it (a silently different expression).
@pytest.mark.parametrize("text, expected", [
    ("\n  -x/m      # damping\n  - y*x/m   # spring\n  - x**3/m  # cubic\n",
     -x / m - x * y / m - x**3 / m),
    ("x +   \\\n  y", x + y),                            # a line continuation
    ("x\n\n   + y\n\n", x + y),                          # blank lines
    ("x  # a trailing comment with ) and ( in it", x),
    ("(x +  # open bracket, comment\n y) * m", (x + y) * m),
])
def test_comments_and_lines_read_as_python_reads_them(text, expected):
    assert parse_expression(text, NAMES) == expected


@pytest.mark.parametrize("text, words", [
    ("# nothing but a comment", "nothing but comments"),
    ("x +\n# the rest is missing", "not a valid expression"),
    ("x)+(y", "unbalanced"),                             # must not parse thanks to our brackets
    ("x # )\n)", "not a valid expression"),
])
def test_comment_forms_that_are_errors(text, words):
    with pytest.raises(ModelError, match=words):
        parse_expression(text, NAMES)


# Issue 20, items 16 and 17: one rule for numbers, a literal or a folded constant that is not a
# normal double (|v| in [2.2250738585072014e-308, 1.7976931348623157e308], or 0) is an error.
@pytest.mark.parametrize("text, words", [
    ("1e-400*x", r"'1e-400': the number is below the range of a normal double .*lost as 0"),
    ("5e-324*x", r"'5e-324': the number is below the range .*a subnormal"),
    ("x + 1e-310", r"'1e-310': the number is below the range"),
    ("1e308*10*x", r"'1e308\*10\*x': the constant is not a finite double"),
    ("x*1e308*10", r"'x\*1e308\*10': the constant is not a finite double"),
    ("1e308 + 1e308 + x", r"the constant is not a finite double"),
    ("1e-200*1e-200*x", r"the constant 1\.000e-400 is below the range of a normal double"),
    ("x/1e308/10", r"the constant 1\.000e-309 is below the range"),
])
def test_numbers_that_are_not_normal_doubles_are_refused(text, words):
    with pytest.raises(ModelError, match=words):
        parse_expression(text, NAMES)


@pytest.mark.parametrize("text, expected", [
    ("2.5e-308*x", sp.Rational(1, 4 * 10**307) * x),  # just above the smallest normal double
    ("0.0*x + 0e5", sp.Integer(0)),                   # zero written as zero is fine
    ("1e154*1e154*x", sp.Integer(10)**308 * x),       # 1e308: in range
])
def test_normal_doubles_at_the_edges_are_kept_exactly(text, expected):
    assert parse_expression(text, NAMES) == expected


def test_a_folded_overflow_names_the_field(write_model):
    import dobc_sym
    text = ('name = "p"\nstates = ["x1", "x2"]\n[dynamics]\nf = ["x2", "1e308*10*x1"]\n'
            'g1 = ["0", "1"]\ng2 = ["0", "1"]\nh = "x1"\n[observer]\np0 = 1.0\n')
    with pytest.raises(ModelError, match=r"dynamics\.f\[1\]: '1e308\*10\*x1': the constant is "
                                         r"not a finite double"):
        dobc_sym.load_model(write_model(text))
