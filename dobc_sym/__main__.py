"""``python -m dobc_sym`` is the ``dobc-sym`` command."""
import sys

from .cli import main

sys.exit(main())
