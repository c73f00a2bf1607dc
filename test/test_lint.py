"""Style: flake8 (line length 99) and pep257-style docstrings on public modules."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
SOURCES = sorted((REPO / "gap_tracking").rglob("*.py")) + sorted((REPO / "launch").glob("*.py"))


@pytest.mark.lint
def test_flake8() -> None:
    proc = subprocess.run([sys.executable, "-m", "flake8", "gap_tracking", "test", "launch",
                           "setup.py"], cwd=REPO, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr


@pytest.mark.lint
@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(REPO)))
def test_public_docstrings(path: Path) -> None:
    """Every module, public class, public function and method has a one-line summary.

    Helpers nested inside a function are implementation details and are skipped.
    """
    tree = ast.parse(path.read_text())
    missing = [] if ast.get_docstring(tree) else ["<module>"]
    public = list(tree.body) + [n for c in tree.body if isinstance(c, ast.ClassDef)
                                for n in c.body]
    for node in public:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef, ast.AsyncFunctionDef)):
            if node.name.startswith("_"):
                continue
            doc = ast.get_docstring(node)
            if doc is None:
                missing.append(f"{node.name} (line {node.lineno})")
            elif not doc.splitlines()[0].strip():
                missing.append(f"{node.name}: summary line is empty")
    assert not missing, f"{path.name}: {', '.join(missing)}"
