"""The C function contract, in one place: each public function's name, return type and
parameters (C types and docs), from which the header's prototypes, the definitions in the .c,
the ``(void)`` casts of unused parameters and the README's call forms are rendered.

A prototype in the header omits ``restrict`` (it means nothing to a caller) and continues
under the opening parenthesis; a definition carries ``restrict`` and continues with four spaces.
Where each breaks its line is part of the spec (``header_breaks``, ``source_breaks``: the
parameters that start a new line), so the files read as they always have.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass


@dataclass(frozen=True)
class Param:
    """One parameter: ``ctype`` is the element type, ``size`` the macro of an array's length
    (an array) or None (``pointer`` says whether it is passed by address)."""

    name: str
    ctype: str
    doc: str
    size: str | None = None
    pointer: bool = False
    out: bool = False          # written through its pointer (``&name`` in a call)
    restrict: bool = True

    def decl(self, restrict: bool) -> str:
        r = "restrict " if restrict and self.restrict else ""
        if self.size is not None:
            return f"{self.ctype} {self.name}[{r}{self.size}]"
        if self.pointer:
            return f"{self.ctype} *{r}{self.name}"
        return f"{self.ctype} {self.name}"


@dataclass(frozen=True)
class FunctionSpec:
    """One public function of the generated C."""

    key: str                   # name without the model's prefix: "observer_update", ...
    c_name: str
    returns: str
    params: tuple[Param, ...]
    doc: str                   # one line: the comment above the definition in the .c
    header_doc: tuple[str, ...] = ()   # the comment above the prototype in the header
    header_breaks: frozenset = frozenset()
    source_breaks: frozenset = frozenset()
    wrap: int | None = None    # break greedily before this column instead (vector models)

    def _render(self, restrict: bool, breaks: frozenset, indent: str) -> str:
        text = f"{self.returns} {self.c_name}("
        line = len(text)
        for i, prm in enumerate(self.params):
            decl = prm.decl(restrict)
            if i:
                if self.wrap is not None:
                    brk = line + len(decl) + 4 > self.wrap
                else:
                    brk = prm.name in breaks
                text += ",\n" + indent if brk else ", "
                line = len(indent) if brk else line + 2
            text += decl
            line += len(decl)
        return text + ")"

    @property
    def prototype(self) -> str:
        """The declaration in the header (without the semicolon)."""
        return self._render(False, self.header_breaks,
                            " " * len(f"{self.returns} {self.c_name}("))

    @property
    def definition(self) -> str:
        """The signature of the definition in the .c."""
        return self._render(True, self.source_breaks, "    ")

    @property
    def call(self) -> str:
        """How a caller writes it: ``NAME_init(s, x0, p)``."""
        args = ", ".join(("&" if p.out else "") + p.name for p in self.params)
        return f"{self.c_name}({args})"

    @property
    def param_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.params)


def function_specs(name: str, n_refs: int, has_control: bool,
                   update_text: str, vector: bool = False) -> dict[str, FunctionSpec]:
    """The functions of the model ``name`` (``n_refs`` references), by key, in file order.

    ``update_text`` says in a line how observer_update advances the observer.  For a
    ``vector`` model (#14) u, u_prev, z, z_dot and w_hat are arrays of ``NAME_NU`` and
    ``NAME_NW`` entries, and disturbance_estimate and control write their array results.
    """
    nx, nr, prm, st = f"{name}_NX", f"{name}_NR", f"{name}_params", f"{name}_state"
    nu, nw = f"{name}_NU", f"{name}_NW"
    s = Param("s", st, "the observer state (opaque)", pointer=True)
    p = Param("p", f"const {prm}", "the parameters", pointer=True)
    x = Param("x", "const double", "the measured state", size=nx)
    dt = Param("dt", "double", "the time since the previous sample")
    if vector:
        w_hat = Param("w_hat", "double", "out: the disturbance estimates at x", size=nw)
        u_prev = Param("u_prev", "const double", "the inputs held since the previous sample",
                       size=nu)
        u_out = Param("u", "double", "out: the inputs to apply", size=nu)
        z = Param("z", "const double", "the observer state z", size=nw)
        u_rhs = Param("u", "const double", "the inputs", size=nu)
        z_dot = Param("z_dot", "double", "out: dz/dt", size=nw)
    else:
        w_hat = Param("w_hat", "double", "out: the disturbance estimate at x", pointer=True,
                      out=True)
        u_prev = Param("u_prev", "double", "the input held since the previous sample")
        u_out = Param("u", "double", "out: the input to apply", pointer=True, out=True)
        z = Param("z", "const double", "the observer state z of eq. (3)", pointer=True)
        u_rhs = Param("u", "double", "the input")
        z_dot = Param("z_dot", "double", "out: dz/dt", pointer=True, out=True)
    # a controller without references takes r as a pointer (never a zero-length array)
    r = (Param("r", "const double", "the references", size=nr) if n_refs else
         Param("r", "const double", "unused (no references; may be NULL)", pointer=True,
               restrict=False))
    specs = [
        FunctionSpec("params_default", f"{name}_params_default", "void",
                     (Param("p", prm, "out: the model file's values", pointer=True),),
                     "the model file's values and the observer gain"),
        FunctionSpec(
            "init", f"{name}_init", "void",
            (s, Param("x0", "const double", "the first sample", size=nx), p),
            "start at x0 with w_hat = 0",
            ("/* Start the observer at the sample x0 with w_hat = 0 (z = -p(x0)).  The input "
             "over the first",
             "   interval is taken as 0; to start the closed loop, call" if has_control else
             "   interval is taken as 0. */",
             *((f"   {name}_dobc_step at x0 with dt = 0. */",) if has_control else ())),
            frozenset({"p"}), frozenset({"p"})),
        FunctionSpec(
            "observer_update", f"{name}_observer_update", "int",
            (s, x, u_prev, dt, p, w_hat),
            "one sample of the observer: from the previous sample to x under u_prev",
            ("/* One sample: advance the observer over dt from the previous sample to the new "
             "measurement x",
             "   under the input u_prev held over that interval, and return w_hat at x.",
             f"   Discretization: {update_text}.",
             f"   Returns 0, {name}_EDT, or {name}_WDOMAIN | {name}_WSTEP bits (see above). */"),
            frozenset({"u_prev"}), frozenset({"x", "p"})),
    ]
    if has_control:
        specs.append(FunctionSpec(
            "dobc_step", f"{name}_dobc_step", "int",
            (s, x, r, dt, p, u_out, w_hat),
            "one control period: the observer update with the last u, then eq. (8)",
            (f"/* One control period: {name}_observer_update with the last u this function "
             "returned",
             "   (0 after init), then u = alpha(x, r) + beta(x) w_hat (eq. 8).  The same return "
             "values. */"),
            frozenset({"r", "u"}), frozenset({"r", "u"})))
    specs += [
        FunctionSpec(
            "observer_rhs", f"{name}_observer_rhs", "void",
            (x, z, u_rhs, p, z_dot),
            "dz/dt of the observer, eq. (3)", ("/* dz/dt of eq. (3) */",),
            frozenset({"p"}), frozenset({"z", "z_dot"})),
        FunctionSpec(
            "disturbance_estimate", f"{name}_disturbance_estimate", "void" if vector else
            "double", (x, z, p, w_hat) if vector else (x, z, p),
            "the disturbance estimate w_hat = z + p(x), eqs. (3) and (6)",
            ("/* w_hat = z + p(x), eq. (3) */",), frozenset({"p"}), frozenset({"z"})),
    ]
    if has_control:
        w_in = (Param("w_hat", "const double", "the disturbance estimates", size=nw) if vector
                else Param("w_hat", "double", "the disturbance estimate"))
        specs.append(FunctionSpec(
            "control", f"{name}_control", "void" if vector else "double",
            (x, w_in, r, p, u_out) if vector else (x, w_in, r, p),
            "the composite law u = alpha(x, r) + beta(x) w_hat, eq. (8)",
            ("/* u = alpha(x, r) + beta(x) w_hat, eq. (8) */",),
            frozenset({"p"}), frozenset({"r"})))
    if vector:
        specs = [dataclasses.replace(spec, wrap=100) for spec in specs]
    return {spec.key: spec for spec in specs}
