"""The package's layers: each subpackage imports only those before it in the data
flow, no module imports one that imports it back, and no project import hides in a
function to dodge either rule. Read from the source (ast), nothing is imported."""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "ramo_drake"
# In the order data flows; a layer may import itself and those before it.
LAYERS = ("config", "geometry", "learning", "cell", "perception", "control", "planning",
          "visualization", "application", "cli")
# Where an import inside a function is the design: the command line loads only what
# its sub-command needs, and the package's top level names its public API lazily.
LAZY_ALLOWED = ("ramo_drake.cli", "ramo_drake")


def _lazy_allowed(module: str) -> bool:
    return module in LAZY_ALLOWED or module.startswith("ramo_drake.cli.")


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _layer(module: str) -> int:
    parts = module.split(".")
    return LAYERS.index(parts[1]) if len(parts) > 1 else len(LAYERS)


def _project_imports(path: Path):
    """(imported module, line, whether inside a function) for every import of a
    ramo_drake module in the file, TYPE_CHECKING blocks included."""
    tree = ast.parse(path.read_text(), filename=str(path))
    found = []

    def visit(node, in_function):
        for child in ast.iter_child_nodes(node):
            inner = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef,
                                                      ast.Lambda))
            if isinstance(child, ast.ImportFrom) and child.level == 0 and child.module and \
                    child.module.split(".")[0] == "ramo_drake":
                # `from ramo_drake import layer`, `from ramo_drake.cli import common`:
                # the submodule is what is imported.
                for a in child.names:
                    submodule = f"{child.module}.{a.name}"
                    found.append((submodule if child.module == "ramo_drake"
                                  or submodule in MODULES else child.module,
                                  child.lineno, inner))
            elif isinstance(child, ast.Import):
                found.extend((a.name, child.lineno, inner) for a in child.names
                             if a.name.split(".")[0] == "ramo_drake")
            visit(child, inner)

    visit(tree, False)
    return found


MODULES = {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}
IMPORTS = {name: _project_imports(path) for name, path in MODULES.items()}


def _known(module: str) -> str:
    """The module an import names (a subpackage's module, or the subpackage)."""
    while module not in MODULES:
        module = module.rsplit(".", 1)[0]
    return module


def test_the_package_has_every_layer_and_nothing_outside_them():
    top = {name.split(".")[1] for name in MODULES if name.count(".") >= 1}
    assert top == set(LAYERS), top ^ set(LAYERS)


@pytest.mark.parametrize("module", sorted(MODULES))
def test_a_module_imports_only_its_own_layer_and_those_before_it(module):
    later = [(imported, line) for imported, line, _ in IMPORTS[module]
             if module != "ramo_drake" and _layer(_known(imported)) > _layer(module)]
    assert not later, f"{MODULES[module]} imports a later layer: {later}"


def test_no_project_import_is_inside_a_function():
    lazy = [f"{MODULES[m]}:{line} imports {imported}" for m, found in IMPORTS.items()
            if not _lazy_allowed(m) for imported, line, inner in found if inner]
    assert not lazy, "\n".join(lazy)


def test_no_module_imports_one_that_imports_it_back():
    graph = {m: {_known(i) for i, _, _ in found} - {m} for m, found in IMPORTS.items()
             if m != "ramo_drake"}
    graph = {m: {i for i in deps if i != "ramo_drake"} for m, deps in graph.items()}
    # Depth-first search for a back edge; report the cycle it closes.
    state, stack = {}, []

    def visit(m):
        state[m] = "open"
        stack.append(m)
        for i in sorted(graph.get(m, ())):
            if state.get(i) == "open":
                cycle = stack[stack.index(i):] + [i]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if i not in state:
                visit(i)
        stack.pop()
        state[m] = "done"

    for m in sorted(graph):
        if m not in state:
            visit(m)


def test_the_checks_see_a_violation(tmp_path):
    # A module of the first layer that imports the application, inside a function.
    bad = tmp_path / "bad.py"
    bad.write_text("import typing\n\n\ndef f():\n"
                   "    from ramo_drake.application.report import write_report\n")
    assert _project_imports(bad) == [("ramo_drake.application.report", 5, True)]
    assert _layer("ramo_drake.config.bad") < _layer(_known("ramo_drake.application.report"))


def test_no_default_argument_is_an_object_shared_by_every_call():
    # `config: ControllerConfig = ControllerConfig()` is built once, when the function
    # is defined: a caller that changes it changes every later call's default.
    shared = []
    for module, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
                for default in node.args.defaults + [d for d in node.args.kw_defaults if d]:
                    built = isinstance(default, (ast.List, ast.Dict, ast.Set)) or (
                        isinstance(default, ast.Call) and isinstance(default.func, ast.Name)
                        and default.func.id[:1].isupper())
                    if built:
                        shared.append(f"{path}:{default.lineno} {ast.unparse(default)}")
    assert not shared, "\n".join(shared)
