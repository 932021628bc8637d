"""The ``dobc-sym`` command: thin — parse flags, call the API, map errors to exit status 2."""
from __future__ import annotations

import argparse
import sys


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # usage errors: one line, exit 2
        self.exit(2, f"error: {message}\n")


def _parser() -> argparse.ArgumentParser:
    from . import __version__

    p = _Parser(prog="dobc-sym", description="Derive nonlinear disturbance observers and "
                "DOBC laws (Chen & Guo 2004) from a symbolic plant, and generate code.")
    p.add_argument("--version", action="version", version=f"dobc-sym {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    d = sub.add_parser("derive", help="derive the observer and control law of a model file")
    d.add_argument("model", metavar="MODEL.toml")
    d.add_argument("--json", action="store_true", help="print one JSON object")
    return p


def _derive(args) -> int:
    from .derivation import derive
    from .model import load_model

    design = derive(load_model(args.model))
    sys.stdout.write(design.to_json() + "\n" if args.json else design.to_text())
    return 0


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    from .errors import DobcError, ModelError

    model = getattr(args, "model", "")
    try:
        return {"derive": _derive}[args.command](args)
    except DobcError as exc:
        located = isinstance(exc, ModelError) and exc.source
        text = str(exc) if located else f"{model}: {exc}"
        print(f"error: {_one_line(text)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130


def _one_line(text: str) -> str:
    return " ".join(text.split())
