"""The layers hold (pyproject.toml's import-linter contracts): the contract layer imports nothing above it,
tasks and methods import only it of the harness, and not each other."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_import_linter_contracts_are_kept():
    lint = Path(sys.executable).with_name("lint-imports")
    out = subprocess.run([str(lint)], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "3 kept, 0 broken" in out.stdout


def test_the_contracts_would_catch_a_method_that_imports_the_application(tmp_path):
    """A contract that cannot fail guards nothing: a copy of the tree with one forbidden import breaks it."""
    import shutil

    copy = tmp_path / "tree"
    for name in ("harness", "tasks", "methods", "pyproject.toml"):
        src = ROOT / name
        (shutil.copytree(src, copy / name, ignore=shutil.ignore_patterns("__pycache__"))
         if src.is_dir() else shutil.copy(src, copy / name))
    bad = copy / "methods" / "reference" / "random_policy.py"
    bad.write_text(bad.read_text() + "\nfrom harness.catalog import METHODS  # noqa: E402,F401\n")
    lint = Path(sys.executable).with_name("lint-imports")
    out = subprocess.run([str(lint), "--no-cache"], cwd=copy, capture_output=True, text=True,
                         env={"PYTHONPATH": str(copy), "PATH": "/usr/bin:/bin"})
    assert out.returncode != 0 and "methods.reference.random_policy -> harness.catalog" in out.stdout, out.stdout
