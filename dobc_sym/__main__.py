"""``python -m dobc_sym`` is the ``dobc-sym`` command (the console script runs :func:`run`)."""
from .cli import main
from .heap import end


def run() -> None:
    """The command as a process: :func:`~dobc_sym.cli.main`'s status is the exit status, and
    the process ends without freeing its heap when nothing else is left to do (heap.py)."""
    end(main())


if __name__ == "__main__":
    run()
