"""The package's shape, checked on its source: layers without circles, small modules and functions.

Read from the source with :mod:`ast`, nothing imported: a module-level import of ``rhnc`` code is an edge
of the dependency graph; the graph must have no cycle. An import inside a function is allowed only for an
optional extra (a third-party package outside the core dependencies) and in the command line, which
imports its sub-commands' heavy modules lazily so that ``rhnc --help`` stays fast. JAX (a core dependency)
may be imported inside a function only in the modules the NumPy-only on-line path loads (the runtime and the
closed loop), which must run without importing it.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "rhnc"
MAX_LINES = 400
MAX_STATEMENTS = 60
# Third-party packages of the optional extras (pyproject's optional-dependencies), imported where used.
EXTRAS = {
    "casadi", "mujoco", "onnx", "onnxruntime", "ray", "yourdfpy", "pinocchio", "example_robot_data",
    "matplotlib", "tqdm", "PIL", "playwright", "daqp", "osqp", "scipy", "cv2", "viser", "websockets",
    "tinympc", "hpipm_python",
}  # fmt: skip
NUMPY_ONLY_ROOTS = ("rhnc.policy.runtime", "rhnc.online.loop")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, ast.Module]:
    return {_module_name(p): ast.parse(p.read_text(), str(p)) for p in sorted(PACKAGE.rglob("*.py"))}


def _imported(node: ast.Import | ast.ImportFrom, module: str, is_package: bool) -> list[str]:
    """Absolute names of the modules an import statement reads."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    base = node.module or ""
    if node.level:
        pkg = module.split(".") if is_package else module.split(".")[:-1]
        pkg = pkg[: len(pkg) - node.level + 1]
        base = ".".join(pkg + ([base] if base else []))
    return [base] + [f"{base}.{a.name}" for a in node.names]


def _is_type_checking(node: ast.If) -> bool:
    return isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING"


def _top_level_imports(tree: ast.Module):
    for node in tree.body:
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        elif isinstance(node, (ast.If, ast.Try)) and not (isinstance(node, ast.If) and _is_type_checking(node)):
            for sub in ast.walk(node):
                if isinstance(sub, (ast.Import, ast.ImportFrom)):
                    yield sub


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    packages = {name for name in modules if (PACKAGE.parent / name.replace(".", "/") / "__init__.py").exists()}
    graph: dict[str, set[str]] = {name: set() for name in modules}
    for name, tree in modules.items():
        for node in _top_level_imports(tree):
            for target in _imported(node, name, name in packages):
                if target in modules and target != name:
                    graph[name].add(target)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_no_import_cycles():
    graph = _graph()
    assert _cycles(graph) == []


def test_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def _function_imports(tree: ast.Module):
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            for sub in ast.walk(node):
                if isinstance(sub, (ast.Import, ast.ImportFrom)):
                    yield node.name, sub


def _closure(graph: dict[str, set[str]], roots) -> set[str]:
    """The modules that importing ``roots`` loads (with the packages above each)."""
    seen: set[str] = set()
    todo = list(roots)
    while todo:
        v = todo.pop()
        if v in seen:
            continue
        seen.add(v)
        parts = v.split(".")
        todo += [w for w in graph[v] if w not in seen]
        todo += [p for k in range(1, len(parts)) if (p := ".".join(parts[:k])) in graph and p not in seen]
    return seen


def test_imports_inside_functions_are_optional_extras():
    numpy_only = _closure(_graph(), NUMPY_ONLY_ROOTS)
    offenders = []
    for name, tree in _modules().items():
        if name.startswith("rhnc.cli"):
            continue
        allowed = EXTRAS | ({"jax"} if name in numpy_only else set())
        for func, node in _function_imports(tree):
            relative = isinstance(node, ast.ImportFrom) and node.level
            roots = {"rhnc"} if relative else {t.split(".")[0] for t in _imported(node, name, False)}
            if not roots <= allowed:
                offenders.append(f"{name}.{func}: {ast.unparse(node)}")
    assert offenders == []


def test_the_numpy_only_path_is_what_the_runtime_and_the_loop_load():
    numpy_only = _closure(_graph(), NUMPY_ONLY_ROOTS)
    assert {"rhnc", "rhnc.policy", "rhnc.policy.runtime", "rhnc.online.loop", "rhnc.problems.joint"} <= numpy_only
    assert not any(m.startswith("rhnc.training") for m in numpy_only)


def test_modules_are_short():
    long = {p.name: n for p in PACKAGE.rglob("*.py") if (n := len(p.read_text().splitlines())) >= MAX_LINES}
    assert long == {}


def _statements(func: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    """Statements in a function's body, nested blocks included, nested functions' bodies excluded."""
    count = 0
    todo = list(func.body)
    while todo:
        node = todo.pop()
        count += 1
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            continue
        for field in ("body", "orelse", "finalbody", "handlers", "cases"):
            todo.extend(getattr(node, field, []) or [])
    return count


def test_functions_are_short():
    long = []
    for name, tree in _modules().items():
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and (n := _statements(node)) >= MAX_STATEMENTS:
                long.append(f"{name}.{node.name}: {n}")
    assert long == []


@pytest.mark.parametrize(
    ("source", "want"),
    [("def f():\n    x = 1\n    if x:\n        y = 2\n    else:\n        y = 3\n    return y\n", 5)],
)
def test_statement_count(source, want):
    func = ast.parse(source).body[0]
    assert _statements(func) == want
