"""What the tests share (#21 item 8): the compilers and their flag sets (compilers.py), the
headless-Chromium driver (chromium.py), the FMU co-simulation (fmu_cosim.py) and the chain
benchmark model (chain.py, which bench/ imports from here).  tests/ is on sys.path under pytest
(the rootdir conftest), so a test imports ``from support.compilers import STRICT``."""
