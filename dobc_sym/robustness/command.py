"""The ``dobc-sym robust`` command (#23 item 5): its summary, its flags and its handler, kept
out of cli.py (which registers them in its tables).  Importing this module costs nothing: every
command's parser reads the flags, and the analysis (numpy, the simulators) loads when it runs."""
from __future__ import annotations

import argparse
import json
import sys

from ..errors import ModelError

#: the command's one-line summary and what it prints or writes (``dobc-sym robust --help``)
SUMMARY = ("analyse the design over the model's uncertain parameters", """
    For the parameters given as `m = { value = 1.0, range = [0.8, 1.2] }`: the local
    (linearised) certificate (the closed loop linearised at the operating point, Hurwitz
    for every parameter of the box by interval Routh-Hurwitz conditions, or refuted with a
    parameter point and its unstable eigenvalue), and the sampled analysis (every corner of
    the box and --samples seeded Latin-hypercube points, each a run of the [simulation]
    scenario with that true plant: the worst peak and steady errors, the runs that diverged
    with their parameters, worst first). Prints a summary, or the JSON with --json;
    --json FILE, --csv and --plot write them. --find-gain --max-error E also searches the
    smallest p0 (or bandwidth) keeping every sampled run's peak error within E.""")

#: the flags of `robust`: (flag, argparse settings)
FLAGS = (
    ("--samples", {"type": int, "default": 32, "metavar": "N",
                   "help": "Latin-hypercube points beside the box's corners (default 32)"}),
    ("--seed", {"type": int, "default": 0, "help": "seed of the Latin-hypercube points"}),
    ("--json", {"nargs": "?", "const": "-", "metavar": "FILE",
                "help": "print the JSON (or write it to FILE)"}),
    ("--csv", {"metavar": "FILE", "help": "write one row per sampled run"}),
    ("--plot", {"metavar": "FILE.png|.svg|.pdf",
                "help": "write the figure (PNG, SVG or PDF by the name's ending)"}),
    ("--find-gain", {"action": "store_true",
                     "help": "search the smallest p0 (or bandwidth) within --max-error"}),
    ("--max-error", {"type": float, "metavar": "E",
                     "help": "the wanted peak output error of every sampled run (--find-gain)"}),
    ("--no-local", {"action": "store_true", "help": "skip the local certificate"}),
    ("--map", {"metavar": "NAME,NAME", "help": "the two uncertain parameters of --plot's map "
                                                 "of the peak error (default the first two)"}),
    ("--settle-time", {"type": float, "metavar": "SECONDS",
                       "help": "the steady error is the peak after this time (default: "
                               "simulate's settling time)"}),
)


def options(parser: argparse.ArgumentParser) -> None:
    """The flags of :data:`FLAGS` on the command's parser."""
    for flag, settings in FLAGS:
        parser.add_argument(flag, **settings)


def run(args) -> int:
    """The command: the outputs checked before the work, the design derived under the time
    budget, the analysis (its runs not bounded by the budget), the files, the summary."""
    # the command's shared steps are cli.py's (loading, the budget, the warnings' lines)
    from ..cli import _budget, _load, _warn, _warnings_to_stderr
    from ..design.derivation import derive
    from ..output import check_files, write_files
    from ..ownership import ROBUST, inputs
    from ..sim.batch import check_seed
    from . import robust, summary_text
    files = {"csv": args.csv, "plot": args.plot, "json": None if args.json == "-" else args.json}
    named = check_files(files, inputs=inputs(args.model), holds=ROBUST)     # before the work
    check_seed(args.seed, "--seed")
    if args.find_gain != (args.max_error is not None):
        raise ModelError("--find-gain and --max-error E go together (the gain search keeps "
                         "every sampled run's peak error within E)")
    design = derive(_load(args), time_budget=_budget(args))
    _warn(args, design)
    with _warnings_to_stderr(args):
        result = robust(design, samples=args.samples, seed=args.seed, local=not args.no_local,
                        max_error=args.max_error, find_gain=args.find_gain,
                        time_budget=_budget(args), settle_time=args.settle_time,
                        map_names=tuple(args.map.split(",")) if args.map else (),
                        progress=False)
        out = {files["json"]: json.dumps(result.to_dict(), indent=2) + "\n",
               args.csv: result.to_csv(), args.plot: args.plot and result.figure_file(str(args.plot))}
    write_files({k: v for k, v in out.items() if k}, inputs=inputs(args.model), kinds=named)
    sys.stdout.write(json.dumps(result.to_dict(), indent=2) + "\n" if args.json == "-" else
                     "" if args.json else summary_text(result))
    return 0


__all__ = ["FLAGS", "SUMMARY", "options", "run"]
