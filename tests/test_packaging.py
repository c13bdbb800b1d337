"""The house: the wheel holds every subpackage, the import graph has no circle, heavy libraries stay lazy."""

import ast
import subprocess
import sys
import zipfile

from conftest import ROOT

PACKAGE = ROOT / "vrbopt"
#: The only libraries that may be imported inside a function (heavy or optional extras: Dask
#: and pyarrow are installed only for a cluster and for Parquet tables).
LAZY = {"casadi", "cvxpy", "matplotlib", "distributed", "pyarrow", "numba"}
#: Imports inside functions on purpose: the command's entry installs its signal handlers before
#: the command line (and with it numpy, SciPy, CasADi) loads.
ON_PURPOSE = {("entry.py", ".cli")}


def module_name(path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def top_level_imports(path) -> set[str]:
    """vrbopt modules imported at module level (relative imports resolved)."""
    tree = ast.parse(path.read_text())
    name = module_name(path)
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    out = set()
    for node in tree.body:
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.startswith("vrbopt"):
                # "from . import jet" imports the submodule jet
                for alias in node.names:
                    sub = f"{target}.{alias.name}"
                    out.add(sub if (ROOT / (sub.replace(".", "/") + ".py")).exists() else target)
        elif isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("vrbopt")}
    return out


def test_the_wheel_contains_every_subpackage(tmp_path):
    subprocess.run([sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "--no-build-isolation", "-q",
                    "-w", str(tmp_path)], check=True, capture_output=True)
    wheel = next(tmp_path.glob("vrbopt-*.whl"))
    names = set(zipfile.ZipFile(wheel).namelist())
    expected = {str(p.relative_to(ROOT)) for p in PACKAGE.rglob("*.py")} | {"vrbopt/py.typed"}
    assert expected <= names, sorted(expected - names)
    assert {p.parent.name for p in PACKAGE.rglob("__init__.py")} >= {"vrbopt", "spline", "transitions", "outputs", "sim"}


def test_no_import_circle():
    graph = {module_name(p): top_level_imports(p) for p in PACKAGE.rglob("*.py")}
    assert len(graph) >= 30 and "vrbopt.checks" in graph["vrbopt.certificate"]  # the walk sees the package
    # a package's __init__ re-exports its children; a child importing its parent package is the
    # only edge allowed back up, so collapse each package onto its __init__ for children only
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node):
        state[node] = 1
        stack.append(node)
        for nxt in graph.get(node, ()):
            if nxt not in graph:
                continue
            if nxt == node or node.startswith(nxt + "."):  # a module importing its own package's names
                continue
            if state.get(nxt) == 1:
                raise AssertionError("import circle: " + " -> ".join(stack[stack.index(nxt):] + [nxt]))
            if not state.get(nxt):
                visit(nxt)
        stack.pop()
        state[node] = 2

    for node in graph:
        if not state.get(node):
            visit(node)


def test_only_heavy_libraries_are_imported_inside_functions():
    hidden = []
    for path in PACKAGE.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                for inner in ast.walk(node):
                    if isinstance(inner, ast.Import):
                        names = [a.name for a in inner.names]
                    elif isinstance(inner, ast.ImportFrom):
                        names = [("." * inner.level) + (inner.module or "")]
                    else:
                        continue
                    hidden += [f"{path.relative_to(ROOT)}:{inner.lineno} {n}" for n in names
                               if n.split(".")[0] not in LAZY and (path.name, n) not in ON_PURPOSE]
    assert not hidden, hidden


def test_import_vrbopt_stays_light():
    code = ("import sys, vrbopt, vrbopt.cli; "
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'casadi', 'cvxpy', 'matplotlib', 'distributed', 'pyarrow', 'numba'}))")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout
    assert out.strip() == "[]"
