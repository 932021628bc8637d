"""Provenance in generated files (issue #12 items 6 and 7): nothing from a path reaches them.

A generated file names its model by the file's base name, escaped
(:func:`dobc_sym.provenance.safe_text`), and by the SHA-256 of its bytes, so the same model
gives the same files from any folder, and a hostile folder name (``*/``, a newline and C text,
quotes, backslashes, ``{{``, ``<script>``) neither reaches them nor breaks the C.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys

import pytest

from conftest import EXAMPLES, ROOT
from support.compilers import CLANG, GCC, STRICT

from dobc_sym.provenance import SAFE, provenance, safe_text

#: a folder name with a comment terminator and a line of C, quotes, a backslash, Jinja and HTML
HOSTILE = 'x*/\nint injected = 1; /* "q\' \\ {{ name }} <script>alert(1)</script> %s'
FRAGMENTS = ["injected", "<script>", "alert(1)", "{{ name }}", "\"q'", "%s"]
TARGETS = [["--target", "c"], ["--target", "c", "--discretization", "rk4"],
           ["--target", "casadi"], ["--target", "casadi-c"]]


def test_safe_text_escapes_every_character_outside_the_safe_set():
    assert safe_text("duffing.toml") == "duffing.toml"
    assert safe_text("arm2_angles-v1.toml") == "arm2_angles-v1.toml"
    assert safe_text("a b*/.toml") == "a%20b%2A%2F.toml"
    assert safe_text("100%") == "100%25"
    assert safe_text("é\n") == "%C3%A9%0A"
    out = safe_text(HOSTILE)
    assert set(out) <= SAFE | {"%"}
    assert out.startswith("x%2A%2F%0Aint%20injected")


def test_provenance_is_the_base_name_and_the_carried_digest(tmp_path):
    class System:
        source = str(tmp_path / "a*b" / 'm "1".toml')
        source_sha256 = "AB" * 32
    origin = provenance(System())
    assert origin.file == "m%20%221%22.toml" and origin.sha256 == "ab" * 32
    assert origin.text == "m%20%221%22.toml"
    System.source, System.source_sha256 = None, "not a digest"
    assert provenance(System()) .file is None and provenance(System()).sha256 is None
    assert provenance(System()).text == "the Python API"


def _generate(model, flags, out, cwd) -> dict[str, bytes]:
    """The files of ``dobc-sym generate`` in a fresh process (CasADi's bytes depend on what the
    process built before, as tests/test_golden.py explains)."""
    run = subprocess.run([sys.executable, "-m", "dobc_sym", "generate", str(model), *flags,
                          "--out", str(out)], capture_output=True, text=True, cwd=cwd,
                         env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert run.returncode == 0, run.stderr
    return {p.name: p.read_bytes() for p in sorted(out.iterdir())}


@pytest.mark.parametrize("flags", TARGETS, ids=lambda f: "-".join(f[1::2]))
def test_same_model_from_two_paths_gives_identical_files(tmp_path, flags):
    """One model given as an absolute path and as a relative path into a hostile folder: every
    file, the marker included, byte for byte the same, and none holds the folder's name."""
    plain, hostile = tmp_path / "plain", tmp_path / HOSTILE
    for folder in (plain, hostile):
        folder.mkdir(parents=True)
        shutil.copy(EXAMPLES / "duffing.toml", folder / "duffing.toml")
    a = _generate(plain / "duffing.toml", flags, tmp_path / "out1", ROOT)
    b = _generate(os.path.join(HOSTILE, "duffing.toml"), flags, tmp_path / "out2", tmp_path)
    assert a == b
    digest = hashlib.sha256((EXAMPLES / "duffing.toml").read_bytes()).hexdigest()
    marker = json.loads(a[".dobc-sym.json"])
    assert marker["model"] == "duffing.toml" and marker["model_sha256"] == digest
    assert marker["target"] == flags[1] and marker["written_by"] == "dobc-sym"
    for name, data in a.items():
        text = data.decode("utf-8", "replace")
        assert str(tmp_path) not in text and "plain" not in text, name
        for frag in FRAGMENTS:
            assert frag not in text, (name, frag)
    if flags[1] == "c":
        assert digest in a["duffing_dobc.c"].decode() and digest in a["README.md"].decode()


@pytest.mark.parametrize("cc", ["gcc", "clang"])
def test_hostile_file_name_compiles_and_is_escaped(tmp_path, cc):
    """The model file's own base name is hostile: it is printed escaped and the C compiles."""
    path = shutil.which(cc)
    if path is None:
        pytest.skip(f"{cc} is not on PATH")
    name = 'd*\n#error x\n"\\{{.toml'
    model = tmp_path / name
    shutil.copy(EXAMPLES / "duffing.toml", model)
    files = _generate(model, ["--target", "c"], tmp_path / "out", tmp_path)
    escaped = "d%2A%0A%23error%20x%0A%22%5C%7B%7B.toml"
    for fname in ("duffing_dobc.c", "duffing_dobc.h", "README.md"):
        text = files[fname].decode()
        assert f"from {escaped}" in text or f"from `{escaped}`" in text, fname
        assert "#error" not in text and "{{" not in text
    assert json.loads(files[".dobc-sym.json"])["model"] == escaped
    res = subprocess.run([path, *STRICT, "-c", str(tmp_path / "out" / "duffing_dobc.c"),
                          "-o", str(tmp_path / "d.o")], capture_output=True, text=True)
    assert res.returncode == 0 and not res.stderr, res.stderr
