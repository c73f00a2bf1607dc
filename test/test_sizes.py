"""The code stays in small rooms: module, class and function sizes, parameter counts and
no import circle among the package's modules (static counts, by ``ast``).

Limits: a module at most 400 lines, a class 250, a function 60 lines and 8 parameters
(``self`` aside). Exempt: argparse builders (``build_parser``: one option a line) and the
compiled kernels (``@njit``: flat on purpose, one argument an array). Nothing is over a
limit; a place that must be for a while is listed in ``OVER`` with its size: it may
shrink, never grow, and once under the limit it must leave the list.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
PACKAGE = REPO / "gap_tracking"
LIMITS = {"module": 400, "class": 250, "function": 60, "parameters": 8}
EXEMPT_FUNCTIONS = {"build_parser"}
OVER: dict[tuple[str, str], int] = {}  # nothing over a limit now


def _compiled(fn: ast.AST) -> bool:
    return any("jit" in ast.unparse(d) for d in getattr(fn, "decorator_list", []))


def measure() -> dict[tuple[str, str], int]:
    """Every place over a limit, with its size."""
    over: dict[tuple[str, str], int] = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = str(path.relative_to(REPO))
        source = path.read_text()
        lines = len(source.splitlines())
        if lines > LIMITS["module"]:
            over[("module", rel)] = lines
        tree = ast.parse(source)
        stack: list[tuple[ast.AST, str]] = [(tree, "")]
        while stack:
            parent, prefix = stack.pop()
            for node in ast.iter_child_nodes(parent):
                if isinstance(node, ast.ClassDef):
                    size = node.end_lineno - node.lineno + 1  # type: ignore[operator]
                    if size > LIMITS["class"]:
                        over[("class", f"{rel}:{prefix}{node.name}")] = size
                    stack.append((node, f"{prefix}{node.name}."))
                elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    stack.append((node, f"{prefix}{node.name}."))
                    if node.name in EXEMPT_FUNCTIONS or _compiled(node):
                        continue
                    size = node.end_lineno - node.lineno + 1  # type: ignore[operator]
                    if size > LIMITS["function"]:
                        over[("function", f"{rel}:{prefix}{node.name}")] = size
                    a = node.args
                    n = len(a.posonlyargs) + len(a.args) + len(a.kwonlyargs)
                    n -= bool(a.args) and a.args[0].arg in ("self", "cls")
                    if n > LIMITS["parameters"]:
                        over[("parameters", f"{rel}:{prefix}{node.name}")] = n
                else:
                    stack.append((node, prefix))
    return over


def test_nothing_new_is_over_a_limit_and_nothing_listed_grew() -> None:
    over = measure()
    new = {k: v for k, v in over.items() if k not in OVER}
    grew = {k: (OVER[k], v) for k, v in over.items() if k in OVER and v > OVER[k]}
    assert not new, f"over the limits {LIMITS}: {new}"
    assert not grew, f"grew (listed, now): {grew}"


def test_a_place_back_under_its_limit_leaves_the_list() -> None:
    over = measure()
    gone = sorted(k for k in OVER if k not in over)
    assert not gone, f"under the limit now, take out of OVER: {gone}"


def _imports(path: Path) -> set[str]:
    """The package's modules ``path`` imports at run time, at any depth of its code (what
    an ``if TYPE_CHECKING:`` block names for annotations only is no import)."""
    tree = ast.parse(path.read_text())
    for block in [n for n in ast.walk(tree) if isinstance(n, ast.If) and
                  ast.unparse(n.test) == "TYPE_CHECKING"]:
        block.body = []
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            continue
        out |= {n for n in names if n.startswith("gap_tracking")}
    return out


def test_no_import_circle() -> None:
    modules = {".".join(p.relative_to(REPO).with_suffix("").parts).removesuffix(".__init__"): p
               for p in PACKAGE.rglob("*.py")}
    edges = {m: {n for n in _imports(p) if n in modules and n != m}
             for m, p in modules.items()}
    # packages' own __init__ modules re-export nothing here: a package import is no edge
    edges = {m: {n for n in e if not modules[n].name == "__init__.py"} for m, e in edges.items()}
    seen: dict[str, int] = {}  # 1: on the path, 2: done

    def visit(m: str, path: list[str]) -> list[str] | None:
        seen[m] = 1
        for n in sorted(edges[m]):
            if seen.get(n) == 1:
                return path + [m, n]
            if n not in seen:
                found = visit(n, path + [m])
                if found:
                    return found
        seen[m] = 2
        return None
    for m in sorted(modules):
        if m not in seen:
            circle = visit(m, [])
            assert circle is None, " -> ".join(circle)


@pytest.mark.parametrize("key", sorted(OVER), ids=lambda k: f"{k[0]}:{k[1]}")
def test_the_list_names_real_places(key: tuple[str, str]) -> None:
    kind, where = key
    assert kind in LIMITS and (REPO / where.split(":")[0]).is_file()


def test_the_nodes_shared_modules_stay_small() -> None:
    """nodes/common: a module a concern, each under 200 lines."""
    sizes = {p.name: len(p.read_text().splitlines())
             for p in (PACKAGE / "nodes" / "common").glob("*.py")}
    assert sizes and all(n < 200 for n in sizes.values()), sizes


def test_no_test_waits_on_a_fixed_sleep_over_200_ms() -> None:
    """Tests wait on conditions (a node's readiness word, a progress line, a process gone),
    not on fixed sleeps: a literal ``sleep`` over 0.2 s is allowed only where the sleep is
    the experiment itself, said on its line ("not a wait")."""
    import re
    long = []
    for path in sorted((REPO / "test").rglob("*.py")):
        for n, line in enumerate(path.read_text().splitlines(), 1):
            for value in re.findall(r"sleep\(([0-9.]+)\)", line):
                if float(value) > 0.2 and "not a wait" not in line:
                    long.append(f"{path.name}:{n}: {line.strip()}")
    assert not long, long


def test_tests_start_processes_through_the_one_fixture() -> None:
    """A test starts a long-lived process through ``conftest.Processes`` (the
    ``processes`` fixture), which ends it and waits until its domain is empty whatever the
    test did; a ``subprocess.Popen`` of its own would need its own clean-up."""
    popen = "subprocess." + "Popen("  # not this line's own
    own = [f"{path.name}:{n}" for path in sorted((REPO / "test").glob("test_*.py"))
           for n, line in enumerate(path.read_text().splitlines(), 1) if popen in line]
    assert not own, own
