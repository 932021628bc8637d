"""Cold start (#25 item 5): a command imports only what it needs.  Not timed (bench/cold_start.py
measures it): what is checked is which modules a fresh process loads, which is what the time
is made of (`dobc_sym.backends.base` cost 343 ms cumulative, numpy and scipy.linalg another
0.2 s, in `dobc-sym derive examples/duffing.toml` before)."""
import json
import subprocess
import sys

from conftest import EXAMPLES, ROOT

HEAVY = ("numpy", "scipy", "casadi", "jinja2", "matplotlib", "dobc_sym.backends",
         "dobc_sym.output", "dobc_sym.ownership", "dobc_sym.sim.batch", "dobc_sym.reporting",
         # what derive does not need either (#25 item 5): the code printers, the CasADi
         # Functions, python-control, the plots and templates, the design cache's reader, the
         # eigenvalue bound of a matrix gain, the simulators, the robustness analysis, Dask
         "dobc_sym.codegen", "dobc_sym.casadi_design", "dobc_sym.interop", "control",
         "dobc_sym.plot", "dobc_sym.templating", "dobc_sym.design.cache",
         "dobc_sym.symbolic.eigen", "dobc_sym.sim.continuous", "dobc_sym.sim.parallel",
         "dobc_sym.robustness.analysis", "dobc_sym.robustness.local", "dask")


def heavy(module: str) -> bool:
    """``module`` is one of :data:`HEAVY` or inside one."""
    return any(module == h or module.startswith(h + ".") for h in HEAVY)


def loaded(code: str) -> set[str]:
    out = subprocess.run([sys.executable, "-c", code + "\nimport sys, json\n"
                          "print(json.dumps(sorted(sys.modules)))"], cwd=ROOT, check=True,
                         capture_output=True, text=True).stdout.splitlines()[-1]
    return set(json.loads(out))


def test_import_dobc_sym_loads_neither_sympy_nor_the_machinery():
    mods = loaded("import dobc_sym")
    assert "sympy" not in mods and not any(heavy(m) for m in mods)


def test_derive_loads_no_backend_numpy_or_output_machinery():
    # Duffing: rho = n = 2 (no zero dynamics: no scipy), a scalar gain (no eigenvalue bound:
    # no numpy), nothing written (no output or ownership rules), no code generated
    mods = loaded("import io, contextlib\nfrom dobc_sym.cli import main\n"
                  "with contextlib.redirect_stdout(io.StringIO()):\n"
                  f"    assert main(['derive', {str(EXAMPLES / 'duffing.toml')!r}]) == 0")
    assert "dobc_sym.design.derivation" in mods
    assert sorted(m for m in mods if heavy(m)) == []


def test_every_public_name_is_there_on_first_use():
    mods = loaded("import dobc_sym\nfor n in dobc_sym.__all__: getattr(dobc_sym, n)\n"
                  "assert sorted(dobc_sym.__all__) == sorted(n for n in dir(dobc_sym) "
                  "if n in dobc_sym.__all__)")
    assert "dobc_sym.backends.base" in mods and "dobc_sym.sim.batch" in mods


#: what a derivation of a scalar model with a bounded-rate observer, no zero dynamics and no
#: parameter ranges never runs (#25 item 2: each module was imported, none of its functions
#: called): the exosystem observer's gain and rows (#22), the lumped disturbance and the
#: signals it reads (#23), the exact verdict on zero dynamics, the vector controller, the design
#: cache's format and checks, the model file's writer and the pole reader of [controller]
NOT_FOR_SCALAR_DERIVE = (
    "dobc_sym.design.exo_gain", "dobc_sym.design.exo_printing", "dobc_sym.design.lumped",
    "dobc_sym.design.signals", "dobc_sym.design.zero_stability", "dobc_sym.design.decoupling",
    "dobc_sym.design.cache_format", "dobc_sym.design.cache_checks", "dobc_sym.model.write",
    "dobc_sym.model.poles")


def test_scalar_derive_loads_none_of_the_other_shapes_parts():
    # Duffing (read by hand): one input, one disturbance, no [disturbance_model], rho = n = 2,
    # no parameter ranges, no [controller] poles; the command prints the text, not --json
    mods = loaded("import io, contextlib\nfrom dobc_sym.cli import main\n"
                  "with contextlib.redirect_stdout(io.StringIO()):\n"
                  f"    assert main(['derive', {str(EXAMPLES / 'duffing.toml')!r}]) == 0")
    assert sorted(m for m in NOT_FOR_SCALAR_DERIVE if m in mods) == []


def test_each_part_is_loaded_where_a_design_needs_it(tmp_path):
    # the other side of the test above: the two-input arm loads the vector controller, the ramp
    # observer the exosystem gain and rows, Duffing with a mass range the lumped disturbance,
    # maglev (its [controller] poles) the pole reader
    code = ("import io, contextlib\nfrom dobc_sym.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            "    assert main(['derive', {!r}]) == 0")
    assert "dobc_sym.design.decoupling" in loaded(code.format(str(EXAMPLES / "arm2_torques.toml")))
    ramp = loaded(code.format(str(EXAMPLES / "duffing_ramp.toml")))
    assert {"dobc_sym.design.exo_gain", "dobc_sym.design.exo_printing"} <= ramp
    ranged = tmp_path / "duffing.toml"
    ranged.write_text((EXAMPLES / "duffing.toml").read_text().replace(
        "m = 1.0 ", "m = { value = 1.0, range = [0.8, 1.2] } "))
    assert "dobc_sym.design.lumped" in loaded(code.format(str(ranged)))
    assert "dobc_sym.model.poles" in loaded(code.format(str(EXAMPLES / "maglev.toml")))
