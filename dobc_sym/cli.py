"""The ``dobc-sym`` command: thin — parse flags, call the API, map errors to exit status 2."""
from __future__ import annotations

from . import heap
_GC_ON = heap.hold()   # every import below: the cyclic collector paused, then frozen (heap.py)
import argparse
import json
import math
import sys
import textwrap
import warnings
from contextlib import contextmanager
from dataclasses import replace

from . import __version__
from .budget import scope
from .design.derivation import derive
from .design.discrete import CHOICES, discretization
from .errors import CodegenWarning, DobcError, ModelError, ReportWarning
from .model import load_model
from .functions import CONSTANTS, FUNCTIONS
from .model.keys import MODEL_FILE
from .provenance import source_date_epoch
from .robustness import command as robust_command
from . import sim  # lazy: the simulators load numpy and CasADi only when a command runs one
heap.release(_GC_ON)   # the backends, output, ownership rules: imported by commands writing files


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # usage errors: one line, exit 2
        self.exit(2, f"error: {message}\n")


def _paragraphs(*texts: str) -> str:
    """Help text in paragraphs, each filled to the terminal-friendly 79 columns."""
    return "\n\n".join(textwrap.fill(" ".join(t.split()), 79, break_on_hyphens=False)
                       for t in texts)


_DESCRIPTION = ("Derive nonlinear disturbance observers and DOBC laws (Chen & Guo 2004) from a "
                "symbolic plant, and generate code.")
def _model_file_summary() -> str:
    """The epilog's paragraph on the model file: every table and key, from
    :data:`~dobc_sym.model.keys.MODEL_FILE` (one list for the help, the page and the tests)."""
    parts = [f"{table} {', '.join(keys)}" if keys else table for table, keys, _ in MODEL_FILE]
    return ("MODEL.toml is a TOML model file: " + "; ".join(parts) + ". Expressions use + - * "
            "/ **, numbers (decimals are exact), the declared names and the functions "
            "listed by `dobc-sym help model`; the file is data, never evaluated. What each key means: `dobc-sym help "
            "model`.")


def _model_file_page() -> str:
    """``dobc-sym help model``: each table and key of a model file with what it holds."""
    out = ["The model file (TOML): its tables and keys.", ""]
    for table, keys, meaning in MODEL_FILE:
        head = f"{table}: {', '.join(keys)}" if keys else table
        out.append(textwrap.fill(f"{head} -- {meaning}", 79, subsequent_indent="    ",
                                 break_on_hyphens=False))
    out += ["", textwrap.fill(_paragraphs(_EXPRESSIONS), 79)]
    return "\n".join(out) + "\n"


_EXPRESSIONS = f"""
    Expressions use numbers (decimals are exact: 0.1 is 1/10), the declared names, + - * / **,
    parentheses, the functions {' '.join(FUNCTIONS)} and the constants {' '.join(CONSTANTS)}
    (step = Heaviside: 0 below 0, 1/2 at 0, 1 above; Min, Max: two or more arguments; sat(x,
    lo, hi) = Min(Max(x, lo), hi); never differentiated: a step or kink where the design would
    differentiate is an error); a # starts a comment to the end of its line. The file is
    data: expressions are parsed against this whitelist, never evaluated.
"""
_EXIT = """
    Exit status: 0 success; 2 bad input (a model file, an option or an output path; one line
    `error: FILE: field: what is wrong` on stderr, nothing written); 1 an internal error (a bug
    of dobc-sym: please report it with the model file); 130 interrupted; 141 the reader of
    stdout closed it (`| head`). `python -m dobc_sym` is the same command.
"""
_BUDGET = ("wall-clock budget of the symbolic work (derivation, certification, printing, code "
           "generation; not the simulation itself): past it the command stops with an error "
           "naming the stage (default 60)")


def _parser(command: str | None = None) -> argparse.ArgumentParser:
    """The command's parser; given the ``command`` about to run, the options of the others
    are left out where building them would import what it does not need (generate's flags
    come from the backends' registry)."""
    raw = argparse.RawDescriptionHelpFormatter
    p = _Parser(prog="dobc-sym", formatter_class=raw, description=_paragraphs(_DESCRIPTION),
                epilog=_paragraphs(_model_file_summary(), _EXIT))
    p.add_argument("--version", action="version", version=f"dobc-sym {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    common = _Parser(add_help=False)
    common.add_argument("--time-budget", type=float, default=60.0, metavar="SECONDS",
                        help=_BUDGET)
    common.add_argument("model", metavar="MODEL.toml", help="the model file (see below)")
    for name, add in (("derive", _derive_options), ("generate", _generate_options),
                      ("simulate", _simulate_options), ("report", _report_options),
                      ("robust", robust_command.options)):
        summary, what = _COMMANDS[name]
        if command not in (None, name) and name == "generate":
            add = _no_options
        add(sub.add_parser(name, parents=[common], help=summary, formatter_class=raw,
                           description=_paragraphs(summary[0].upper() + summary[1:] + ".", what),
                           epilog=_paragraphs(_model_file_summary(), _EXIT)))
    topics = sub.add_parser("help", help="print a help page: `dobc-sym help model`, every "
                            "table and key of a model file", formatter_class=raw)
    topics.add_argument("topic", choices=("model",), help="model: the model file's tables "
                        "and keys")
    return p


#: each command: its one-line summary and what it prints or writes
_COMMANDS = {
    "derive": ("derive the observer and control law of a model file", """
        Prints every quantity of the design, one a line (relative degree, L_f^(rho-1) h, n, n0,
        p0, p, l, z_dot, w_hat, the matching condition, g0, beta, alpha, u, the bound (7)), or
        with --json one JSON object of the same quantities."""),
    "generate": ("generate code for the observer and controller", """
        Writes the files of --target into the folder --out (replaced whole when it holds an
        earlier dobc-sym output of the same target; other files need --force) and prints one
        line: `wrote N files to DIR: FILE, ...` (`1 file` for one)."""),
    "simulate": ("simulate the closed loop with and without the observer", """
        Runs the model's [simulation] scenario with the observer and the composite law (8) and
        with the baseline alone. Without --json it prints the summary as one JSON object on
        stdout: the peak and final output errors with and without the observer, the peak
        estimation error |w - w_hat| and the bound (7), p0 and n0 (and monte_carlo with
        --monte-carlo); with --json FILE it writes the summary there and prints nothing. --csv and --plot write every sample and the figure.
        [simulation] compare = ["baseline", "pid", "ladrc"] adds a PID and a linear ADRC tuned
        to the baseline's bandwidth on the same scenario (the summary's "compare"; [simulation]
        ladrc = {observer_bandwidth, controller_bandwidth, b0} tunes the ADRC)."""),
    "report": ("write the design as a document (Markdown, LaTeX or one HTML page)", """
        Writes -o FILE, a .md, .tex or .html report: the model, every derived quantity with the
        paper's equation number, the sampled-time limits, the warnings and, with a
        [simulation] table, the closed-loop figure and its summary (beside a .md or .tex as
        NAME-figure.png; embedded in the .html). It names the model file (base name) and its
        SHA-256, the dobc-sym version and the date (SOURCE_DATE_EPOCH fixes the date). Prints
        one line: `wrote FILE`."""),
    "robust": robust_command.SUMMARY,          # the command of #23 item 5, its own module
}


def _no_options(parser: argparse.ArgumentParser) -> None:
    """A command that will not run: its summary is listed, its flags are not built."""


def _command(argv: list[str] | None) -> str | None:
    """The command ``argv`` names (its first word that is one), None if none."""
    words = sys.argv[1:] if argv is None else argv
    return next((w for w in words if w in _COMMANDS), None)


def _derive_options(d: argparse.ArgumentParser) -> None:
    d.add_argument("--json", action="store_true", help="print one JSON object")


_DISCRETIZATIONS = CHOICES   # the --discretization choices, the registry's, its default first


def _generate_options(g: argparse.ArgumentParser) -> None:
    from .backends.base import BACKENDS, options as backend_options
    g.add_argument("--target", required=True, choices=tuple(BACKENDS),
                   help="; ".join(f"{b.name}: {b.summary}" for b in BACKENDS.values()))
    g.add_argument("--out", required=True, metavar="DIR", help="output folder (written whole)")
    # one flag per public option of the targets' configs (:mod:`dobc_sym.backends.options`)
    for key, spec in backend_options().items():
        settings = {k: v for k, v in spec.items() if k != "help"}
        g.add_argument("--" + key.replace("_", "-"), default=None,
                       help=spec["help"](_targets_taking(key)), **settings)
    g.add_argument("--force", action="store_true",
                   help="write into a folder that holds files dobc-sym did not write")


def _targets_taking(option: str) -> str:
    """The targets whose registry entry takes ``option``: "c and fmu"."""
    from .backends.base import BACKENDS
    return " and ".join(b.name for b in BACKENDS.values() if option in b.options)


def _simulate_options(s: argparse.ArgumentParser) -> None:
    s.add_argument("--t-final", type=float, help="end time (overrides [simulation] t_final)")
    s.add_argument("--dt", type=float, help="output sample time")
    s.add_argument("--x0", help="initial state, comma-separated")
    s.add_argument("--csv", metavar="FILE", help="write every sample of both runs")
    s.add_argument("--json", metavar="FILE", help="write the summary (else it is printed)")
    s.add_argument("--plot", metavar="FILE.png|.svg|.pdf",
                   help="write the figure (PNG, SVG or PDF by the name's ending)")
    s.add_argument("--monte-carlo", type=int, metavar="N",
                   help="also run N plant-parameter samples (see --vary)")
    s.add_argument("--vary", action="append", default=[], metavar="NAME=FRACTION",
                   help="uniform relative spread of a plant parameter for --monte-carlo "
                        "(repeatable; default every parameter of f, g1, g2 at 0.2)")
    s.add_argument("--seed", type=int, default=0, help="seed of the Monte-Carlo samples")
    s.add_argument("--settle-time", type=float, metavar="SECONDS",
                   help="measure the output error after this time too (default: the 2 %% "
                        "settling time of the slowest mode, the observer's certified rate or "
                        "the baseline loop's poles at x0; the summary's settle_time_rule)")
    s.add_argument("--max-samples", type=int, metavar="N",
                   help="refuse a run of more output samples (default 200000; the CSV holds "
                        "one row per sample)")
    s.add_argument("--max-runs", type=int, metavar="N",
                   help="refuse --monte-carlo above this many runs (default 10000)")
    _sweep_options(s)


def _sweep_options(s: argparse.ArgumentParser) -> None:
    """The Monte-Carlo flags of #23 items 3 and 6: what the design varies, where runs go."""
    s.add_argument("--vary-design", action="append", default=[], metavar="NAME=FRACTION",
                   help="uniform relative spread of a design parameter (a controller gain, a "
                        "parameter of the observer's model) for --monte-carlo: the observer "
                        "and controller are re-bound to the sampled value in each run "
                        "(repeatable; by default the design keeps its nominal values)")
    s.add_argument("--jobs", type=int, metavar="N",
                   help="worker processes for --monte-carlo (default: every core)")
    s.add_argument("--scheduler", metavar="ADDRESS",
                   help="run --monte-carlo on this Dask scheduler (needs dask[distributed])")
    s.add_argument("--progress", action="store_true",
                   help="show a progress bar with the time left on stderr (default: when "
                        "stderr is a terminal)")
    s.add_argument("--runs-csv", metavar="FILE",
                   help="write one line per --monte-carlo run (its parameters and measures), "
                        "streamed in run order")


def _report_options(r: argparse.ArgumentParser) -> None:
    r.add_argument("-o", "--output", required=True, metavar="FILE",
                   help="the report: FILE.md, FILE.tex or FILE.html")
    r.add_argument("--code", metavar="DIR",
                   help="list the files of this generated folder with their SHA-256")
    r.add_argument("--no-simulation", action="store_true",
                   help="skip the [simulation] table (no figure, no summary)")


def _report(args) -> int:
    from .output import check_files
    from .ownership import inputs
    from .reporting import check_code, format_of, report
    format_of(args.output)                 # the output and --code are checked before the work
    check_files({"report": args.output}, inputs=inputs(args.model, args.code))
    check_code(args.code)
    system = _load(args)
    check_code(args.code, system)          # generated from this model, before the derivation
    design = derive(system, time_budget=_budget(args))
    _warn(args, design)
    with _warnings_to_stderr(args, ReportWarning):   # a --code file edited since generated
        report(design, args.output, simulation=not args.no_simulation, code=args.code)
    print(f"wrote {args.output}")
    return 0


def _load(args):
    """The model, with its [simulation] table checked too: a broken table is found by every
    command, not only by simulate."""
    system = load_model(args.model)
    if system.simulation is not None:
        sim.scenario_from_table(system, system.simulation)
    return system


def _derive(args) -> int:
    with heap.paused():   # the printing, like the derivation, makes next to no cycles
        design = derive(_load(args), time_budget=_budget(args))
        out = design.to_json() + "\n" if args.json else design.to_text()
    sys.stdout.write(out)
    if args.json:  # the text output lists them itself
        _warn(args, design)
    return 0


def _warn(args, design) -> None:
    for w in design.warnings:
        print(f"warning: {args.model}: {w}", file=sys.stderr)


def _budget(args) -> float:
    if not args.time_budget > 0:
        raise ModelError(f"--time-budget must be positive, not {args.time_budget}")
    return args.time_budget


def _generate(args) -> int:
    from .backends.base import BACKENDS, generate, options as backend_options
    from .output import check_directory
    from .ownership import inputs
    check_directory(args.out, force=args.force, backend=args.target,  # before the work
                    inputs=inputs(args.model))
    options = {key: getattr(args, key) for key in backend_options()
               if getattr(args, key) is not None}
    for key in options:
        if key not in BACKENDS[args.target].options:
            flag = "--" + key.replace("_", "-")
            raise ModelError(f"{flag} applies to --target {_targets_taking(key)} only")
    if args.discretization is not None:
        try:
            discretization(args.discretization)
        except ModelError as e:
            raise e.located(field="--discretization") from None
    design = derive(_load(args), time_budget=_budget(args))
    _warn(args, design)
    with _warnings_to_stderr(args, CodegenWarning):
        files = generate(design, args.target, out=args.out, force=args.force, **options)
    count = f"{len(files)} file{'s' if len(files) != 1 else ''}"
    print(f"wrote {count} to {args.out}: {', '.join(sorted(files))}")
    return 0


def _simulate(args) -> int:
    from .output import check_files, streamed_file
    from .ownership import inputs
    from .sim.scenario import defaults_note, scenario_from_table
    read = inputs(args.model)
    named = check_files({"csv": args.csv, "json": args.json, "plot": args.plot,  # before work
                         "runs-csv": args.runs_csv}, inputs=read)
    sim.check_seed(args.seed, "--seed")          # with or without --monte-carlo (#20 item 4)
    design = derive(_load(args), time_budget=_budget(args))   # a bad table: before deriving
    _warn(args, design)
    system = design.system
    scenario = scenario_from_table(system, system.simulation)
    note = defaults_note(system, {k for k in _FLAGS if getattr(args, k) is not None}, _FLAGS)
    if note:                               # the run's defaults, said (#24 item 8)
        print(f"warning: {args.model}: {note}", file=sys.stderr)
    over = {}
    for key in ("t_final", "dt"):
        value = getattr(args, key)
        if value is not None and not value > 0:
            raise ModelError(f"{_FLAGS[key]} must be positive, not {value}")
        if value is not None:
            over[key] = value
    if args.x0 is not None:
        try:
            x0 = tuple(float(v) for v in args.x0.split(","))
        except ValueError:
            raise ModelError(f"--x0 must be comma-separated numbers, not {args.x0!r}") from None
        if len(x0) != len(system.states):
            raise ModelError(f"--x0 has {len(x0)} values, expected {len(system.states)}")
        if not all(math.isfinite(v) for v in x0):
            raise ModelError(f"--x0 must be finite numbers, not {args.x0!r}")
        over["x0"] = x0
    if over:
        scenario = replace(scenario, **over)
    limits = _limits(args, scenario)     # before anything is allocated
    with _warnings_to_stderr(args), streamed_file(args.runs_csv, inputs=read, kinds=named) as runs:
        monte_carlo = _monte_carlo(args, design, scenario, limits)   # checked before any run
        result = sim.simulate(design, scenario, settle_time=args.settle_time,
                              max_samples=limits["max_samples"])
        summary = result.summary()
        batch = None
        if monte_carlo is not None:
            batch, summary["monte_carlo"] = monte_carlo(runs)
        _write_simulation(args, result, summary, batch, read, named)
    if not args.json:
        sys.stdout.write(json.dumps(summary, indent=2) + "\n")
    return 0


def _monte_carlo(args, design, scenario, limits):
    """None without --monte-carlo; else the samples of --vary and --vary-design (checked now:
    a name no part of the run uses is an error before anything runs) and the call that runs
    them, streaming to a CSV stream, and returns (the batch, its summary)."""
    if args.monte_carlo is None:
        return None
    spread = _spread(args.vary, design)
    design_spread = _spread(args.vary_design, design, default={}, flag="--vary-design")
    samples = sim.parameter_samples(design, args.monte_carlo, spread, seed=args.seed,
                                    max_runs=limits["max_runs"])
    designs = sim.design_parameter_samples(
        design, args.monte_carlo, design_spread, seed=args.seed, max_runs=limits["max_runs"],
        scenario=scenario) if design_spread else None

    def run(runs_csv):
        batch = sim.simulate_batch(design, samples, scenario, settle_time=args.settle_time,
                                   design_samples=designs, jobs=args.jobs,
                                   scheduler=args.scheduler, progress=args.progress or None,
                                   runs_csv=runs_csv, **limits)
        from .sim.vary import described
        return batch, {"spread": spread, "seed": args.seed, **batch.spread(),
                       "varied": described(design, spread, design_spread)}
    return run


def _write_simulation(args, result, summary, batch, read, named) -> None:
    from .output import write_files
    files = {}
    if args.csv:
        files[args.csv] = result.to_csv()
    if args.json:
        files[args.json] = json.dumps(summary, indent=2) + "\n"
    if args.plot:
        from .plot import figure_file  # deferred: matplotlib is optional and slow to import
        files[args.plot] = figure_file(result, batch, str(args.plot))
    write_files(files, inputs=read, kinds=named)


#: the scenario's fields the command sets by flag (the others only a [simulation] table)
_FLAGS = {"t_final": "--t-final", "dt": "--dt", "x0": "--x0"}


def _limits(args, scenario) -> dict:
    """--max-samples and --max-runs (library defaults when not given), checked with the grid
    and --monte-carlo before any simulation."""
    out = {"max_samples": sim.DEFAULT_MAX_SAMPLES, "max_runs": sim.DEFAULT_MAX_RUNS}
    for key, flag in (("max_samples", "--max-samples"), ("max_runs", "--max-runs")):
        value = getattr(args, key)
        if value is not None:
            if value < (2 if key == "max_samples" else 1):
                raise ModelError(f"{flag} must be a positive number, not {value}")
            out[key] = value
    if args.settle_time is not None and not 0 <= args.settle_time < scenario.t_final:
        raise ModelError(f"--settle-time must be in [0, t_final = {scenario.t_final:g}), "
                         f"not {args.settle_time}")
    from .sim.scenario import check_size
    check_size(scenario, out["max_samples"])
    if args.monte_carlo is not None:
        if args.monte_carlo < 1:
            raise ModelError("--monte-carlo needs a positive number of runs")
        sim.check_runs(args.monte_carlo, out["max_runs"])
        if args.jobs is not None and args.jobs < 1:
            raise ModelError(f"--jobs must be a positive number, not {args.jobs}")
    else:
        for flag, given in (("--vary", args.vary), ("--vary-design", args.vary_design),
                            ("--jobs", args.jobs), ("--scheduler", args.scheduler),
                            ("--runs-csv", args.runs_csv)):
            if given:
                raise ModelError(f"{flag} applies to --monte-carlo runs: give --monte-carlo N "
                                 "too")
    return out


@contextmanager
def _warnings_to_stderr(args, category=None):
    """The simulation's warnings (a run diverged, left the domain), or those of ``category``
    (a backend's), as `warning: FILE: …`."""
    category = category or sim.SimulationWarning
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", category)
        yield
    for w in caught:
        if issubclass(w.category, category):
            print(f"warning: {args.model}: {_one_line(str(w.message))}", file=sys.stderr)
        else:
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)


def _spread(items: list[str], design, default=None, flag="--vary") -> dict[str, float]:
    """NAME=FRACTION items as {name: fraction}; without any, ``default`` (None: every
    parameter of f, g1, g2 at 0.2)."""
    if not items and default is not None:
        return default
    if not items:
        system = design.system
        plant = set().union(*(e.free_symbols for e in (*system.f, *system.g1, *system.g2)))
        return {s.name: 0.2 for s in system.parameters if s in plant}
    out = {}
    for item in items:
        name, _, frac = item.partition("=")
        try:                  # no '=': frac is '', not a number either
            out[name.strip()] = float(frac)
        except ValueError:
            raise ModelError(f"{flag} takes NAME=FRACTION, not {item!r}") from None
    return out


def main(argv: list[str] | None = None) -> int:
    args = _parser(_command(argv)).parse_args(argv)
    if args.command == "help":
        sys.stdout.write(_model_file_page())
        return 0
    model = getattr(args, "model", "")
    run = {"derive": _derive, "generate": _generate, "simulate": _simulate,
           "report": _report, "robust": robust_command.run}[args.command]
    try:
        source_date_epoch()                 # before scipy's import reads it (numpy's f2py)
        if args.command in ("simulate", "robust"):   # the budget bounds symbolic work, not runs
            return run(args)
        with scope(_budget(args), f"dobc-sym {args.command}"):
            return run(args)                # derivation, printing, generation: one deadline
    except DobcError as exc:
        located = isinstance(exc, ModelError) and exc.source
        text = str(exc) if located else f"{model}: {exc}"
        print(f"error: {_one_line(text)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:   # the reader of stdout went away (`| head`): not a bug of ours
        return heap.closed_pipe()
    except Exception as exc:  # a bug of ours: still one line, and a distinct exit status
        print(f"error: {model}: internal error ({type(exc).__name__}: {_one_line(str(exc))[:300]}); "
              "please report it with the model file", file=sys.stderr)
        return 1


#: an error line repeats at most this many characters of what it quotes
MAX_ERROR = 1_000


def _one_line(text: str) -> str:
    line = " ".join(text.split())
    if len(line) > MAX_ERROR:
        line = line[:MAX_ERROR - 40] + f" ... ({len(line) - MAX_ERROR + 40} more characters)"
    return line
