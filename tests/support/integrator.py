"""The integrator x' = u + w, y = x with p0 = 10 (n = 1): the loop whose figures have closed
forms (tests of the metrics, the noise, the figure); a test appends its [controller] and
[simulation]."""
from pathlib import Path

import dobc_sym

INTEGRATOR = """\
states = ["x"]
[dynamics]
f = ["0"]
g1 = ["1"]
g2 = ["1"]
h = "x"
[observer]
p0 = 10
"""


def derive_text(folder: Path, text: str, name: str = "model.toml"):
    """The design of the model ``text``, written to ``folder``/``name`` first."""
    path = Path(folder) / name
    path.write_text(text)
    return dobc_sym.derive(dobc_sym.load_model(path))
