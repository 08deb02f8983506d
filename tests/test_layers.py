"""The package's structure, read from its sources with ``ast``: layers that import one way only.

The folders are the layers, from the space discretisation up to the interface. A module may import
from its own layer and the layers below it, never from a layer above; the module-level imports
between jaxsph's modules form no cycle; no function imports one of jaxsph's own modules (only
optional heavy dependencies, such as matplotlib or optax, may be imported late), except in the
modules of :data:`LATE_IMPORTS` (the command line and the package's lazy names, so that
``jaxsph --help``, ``--version`` and ``list`` answer without importing JAX; their late imports
still run down the layers); and no module grows past :data:`MAX_LINES` lines. These tests fail on the first import that breaks the order, so
the diagram in ``LAYERS`` stays true.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "jaxsph"

#: bottom to top: each entry is a layer, a tuple of module-name prefixes (``jaxsph.`` left out)
LAYERS = (
    ("_errors", "_compat", "_compile", "_minmax", "_stored", "_progress", "_static", "_defaults",
     "_cache", "_user_files"),  # foundations
    ("space",),  # particles, kernels, boundaries, neighbours, pair weights, reconstruction
    ("schemes",),  # the pair toolkit, fluxes, one module per scheme, wb's kernel and adjoint, blocks
    ("effects",),  # friction, rain
    ("model",),  # state, parameters, the semi-discrete model
    ("stepping",),  # status, integrators, step, rollout, drivers, ensembles, threads
    ("scenes",),  # scene values, built-in scenes, exact solutions, adversarial scenes, user files
    ("problem", "result", "api"),  # the interface: setup, simulate, run, Problem, Result
    ("studies",),  # calibration, budget, stability, accuracy-cost, demo, plotting, tables
    ("cli", "cli_settings", "cli_studies", "__main__", "__init__"),  # the command line and the public names
)
#: the modules whose functions may import jaxsph's own modules: the top layer, which loads the
#: heavy modules (and JAX) only once a command or a name needs them
LATE_IMPORTS = ("jaxsph.cli", "jaxsph.cli_settings", "jaxsph.cli_studies", "jaxsph")
#: the longest a module may be (lines)
MAX_LINES = 450


def modules() -> dict[str, Path]:
    """``{dotted name: path}`` of every module of the package (``jaxsph.x.y``; a package's
    ``__init__`` is named after the package)."""
    found = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        found[".".join(parts)] = path
    return found


MODULES = modules()


def layer(name: str) -> int:
    """The layer of module ``name`` (``jaxsph.__init__`` is the package itself: the top)."""
    if name == "jaxsph":
        return len(LAYERS) - 1
    first = name.split(".")[1]
    for i, prefixes in enumerate(LAYERS):
        if first in prefixes:
            return i
    raise AssertionError(f"module {name} is in no layer of tests/test_layers.py: LAYERS; add it")


def resolve(importer: str, path: Path, node: ast.ImportFrom | ast.Import) -> list[str]:
    """The jaxsph modules an import statement of module ``importer`` reads."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names if a.name == "jaxsph" or a.name.startswith("jaxsph.")]
    if node.level:
        package = importer.split(".") if path.name == "__init__.py" else importer.split(".")[:-1]
        base = ".".join(package[: len(package) - (node.level - 1)])
        target = base + ("." + node.module if node.module else "")
    else:
        target = node.module or ""
    if not (target == "jaxsph" or target.startswith("jaxsph.")):
        return []
    names = [f"{target}.{a.name}" for a in node.names]
    submodules = [n for n in names if n in MODULES]
    return submodules if len(submodules) == len(names) else [target] + submodules


def imports(name: str, path: Path):
    """``(module_level, in_functions)``: the jaxsph modules ``name`` imports at module level and
    inside functions, each with its line."""
    tree = ast.parse(path.read_text(), str(path))
    top, late = [], []

    def visit(node, inside):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                for target in resolve(name, path, child):
                    (late if inside else top).append((target, child.lineno))
            visit(child, inside or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)))

    visit(tree, False)
    return top, late


GRAPH = {name: imports(name, path) for name, path in MODULES.items()}


def test_every_module_is_in_a_layer():
    for name in MODULES:
        layer(name)


def test_imports_run_down_the_layers():
    wrong = [f"{MODULES[name].relative_to(PACKAGE.parent)}:{line}: {name} (layer {layer(name)}) imports "
             f"{target} (layer {layer(target)})"
             for name, (top, late) in GRAPH.items() for target, line in top + late if layer(target) > layer(name)]
    assert not wrong, "imports against the order of layers:\n" + "\n".join(wrong)


def test_no_function_imports_one_of_jaxsphs_own_modules():
    late = [f"{MODULES[name].relative_to(PACKAGE.parent)}:{line}: imports {target} inside a function"
            for name, (_, inside) in GRAPH.items() if name not in LATE_IMPORTS for target, line in inside]
    assert not late, "\n".join(late)


def test_no_import_cycle():
    edges = {name: sorted({t for t, _ in top if t in MODULES and t != name}) for name, (top, _) in GRAPH.items()}
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node):
        state[node] = 1
        path.append(node)
        for nxt in edges[node]:
            if state.get(nxt) == 1:
                cycle = path[path.index(nxt):] + [nxt]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if nxt not in state:
                visit(nxt)
        path.pop()
        state[node] = 2

    for name in edges:
        if name not in state:
            visit(name)


@pytest.mark.parametrize("name", sorted(MODULES))
def test_module_fits_in_your_head(name):
    lines = len(MODULES[name].read_text().splitlines())
    assert lines <= MAX_LINES, f"{name} has {lines} lines (at most {MAX_LINES}): split it by job"


def test_the_checks_can_fail():
    """The resolver sees an upward and a late import where there is one (checked on made-up
    sources, so that an empty graph cannot pass the tests above)."""
    source = ("from ..api import setup\n"
              "def f():\n    from . import step\n")
    tree = ast.parse(source)
    fake = PACKAGE / "stepping" / "driver.py"
    targets = [t for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)
               for t in resolve("jaxsph.stepping.driver", fake, node)]
    assert targets == ["jaxsph.api", "jaxsph.stepping.step"]
    assert layer("jaxsph.api") > layer("jaxsph.stepping.driver")
    assert len(GRAPH) > 40 and sum(len(top) for top, _ in GRAPH.values()) > 100
    assert set(LATE_IMPORTS) <= set(MODULES) and GRAPH["jaxsph.cli"][1]  # the exception is in use
