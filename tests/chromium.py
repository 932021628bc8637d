"""Moved to tests/support/chromium.py (#21 item 8); this name stays importable for one release."""
import sys

from support.chromium import *  # noqa: F401,F403
from support.chromium import main

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
