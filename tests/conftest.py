import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


def scalar_examples() -> list:
    """The examples with one input and one bounded-rate disturbance, sorted: what the tests of
    the scalar C API run over (tests/test_c.py checks the vector C the same ways; the exosystem
    observer's C, tests/test_exosystem_c.py)."""
    import tomllib
    return sorted(p for p in EXAMPLES.glob("*.toml")
                  if not {"inputs", "disturbances", "disturbance_model"}
                  & set(tomllib.loads(p.read_text())))


@pytest.fixture
def write_model(tmp_path):
    """Write a TOML model text (dedented) to a file and return its path."""
    def write(text: str, name: str = "model.toml") -> Path:
        path = tmp_path / name
        path.write_text(textwrap.dedent(text))
        return path
    return write


@pytest.fixture
def duffing_path() -> Path:
    return EXAMPLES / "duffing.toml"


def pytest_addoption(parser):
    parser.addoption("--update-golden", action="store_true",
                     help="rewrite tests/golden/ from what the code generates now")


@pytest.fixture
def update_golden(request) -> bool:
    return request.config.getoption("--update-golden")
