"""The architecture as a rule on the imports (docs/architecture.md), checked like import-linter
would: each layer imports only from the layers below it, no module imports itself back
through others, and the commands that only read files never load the compiler."""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("blocks", "controller", "plant", "hil")

# bottom up; a module of a layer may import its own layer and every layer listed before it
LAYERS = ("blocks", "controller", "plant", "hil.can", "hil.sim", "hil.nodes", "hil.runs", "hil.campaigns",
          "hil.formats", "hil.cli")
# controller and plant are siblings: neither may import the other
SIBLINGS = {("controller", "plant"), ("plant", "controller")}


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for f in sorted((ROOT / pkg).rglob("*.py")):
            parts = f.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = f
    return out


MODULES = _modules()


def _imports(path: Path, top_level_only: bool) -> set[str]:
    """Project modules imported by `path` (all imports, or only those run at import time)."""
    tree = ast.parse(path.read_text(), str(path))
    nodes = tree.body if top_level_only else list(ast.walk(tree))
    if top_level_only:  # module-level statements, including those inside if/try at top level
        stack, nodes = list(tree.body), []
        while stack:
            n = stack.pop()
            nodes.append(n)
            if isinstance(n, (ast.If, ast.Try)):
                stack += n.body + n.orelse + getattr(n, "finalbody", []) + [s for h in getattr(n, "handlers", []) for s in h.body]
    found = set()
    for n in nodes:
        if isinstance(n, ast.Import):
            names = [a.name for a in n.names]
        elif isinstance(n, ast.ImportFrom) and n.level == 0 and n.module:
            names = [n.module] + [f"{n.module}.{a.name}" for a in n.names]
        else:
            continue
        for name in names:
            if name.split(".")[0] in PACKAGES:
                # the longest prefix that is a module of the project
                parts = name.split(".")
                while parts and ".".join(parts) not in MODULES:
                    parts.pop()
                if parts:
                    found.add(".".join(parts))
    return found


def _layer(module: str) -> str:
    best = max((lay for lay in LAYERS if module == lay or module.startswith(lay + ".")), key=len, default=None)
    assert best is not None, f"{module} belongs to no layer (add it to LAYERS or to a layer's package)"
    return best


def test_every_hil_module_lives_in_a_layer_subpackage():
    loose = [m for m in MODULES if m.startswith("hil.") and m.count(".") == 1 and m.split(".")[1] not in
             {lay.split(".")[1] for lay in LAYERS if lay.startswith("hil.")}]
    assert loose == [], f"modules directly in hil/ (put them in a layer): {loose}"


def test_the_hil_package_itself_imports_nothing():
    # so that importing one layer never drags in the others
    assert _imports(MODULES["hil"], top_level_only=False) == set()


@pytest.mark.parametrize("module", sorted(m for m in MODULES if m != "hil"))
def test_a_module_imports_only_its_own_layer_and_the_layers_below(module):
    mine = _layer(module)
    allowed = set(LAYERS[: LAYERS.index(mine) + 1])
    bad = []
    for imp in sorted(_imports(MODULES[module], top_level_only=False)):
        theirs = _layer(imp)
        if theirs not in allowed or (mine.split(".")[0], theirs.split(".")[0]) in SIBLINGS:
            bad.append(f"{imp} ({theirs})")
    assert bad == [], f"{module} ({mine}) imports from a layer above it or a sibling: {', '.join(bad)}"


@pytest.mark.parametrize("module", sorted(m for m in MODULES if m.startswith("hil.can")))
def test_the_can_layer_knows_neither_the_controller_nor_the_plant(module):
    # the bus layer is shared by both nodes and by tools that never run a TCU: what it needs of
    # the number formats (blocks.fixedpoint) lives below both
    bad = sorted(i for i in _imports(MODULES[module], top_level_only=False) if i.split(".")[0] in ("controller", "plant"))
    assert bad == [], f"{module} imports {', '.join(bad)}"


def test_no_import_cycles():
    # function-local imports count: a cycle through them is still two modules that cannot be
    # understood (or moved) one without the other
    graph = {m: _imports(p, top_level_only=False) - {m} for m, p in MODULES.items()}
    # a package's __init__ being imported by its submodules is how Python works: drop parents
    for m, deps in graph.items():
        graph[m] = {d for d in deps if not m.startswith(d + ".")}
    state: dict[str, int] = {}
    path: list[str] = []

    def visit(m):
        state[m] = 1
        path.append(m)
        for d in sorted(graph.get(m, ())):
            if state.get(d) == 1:
                cycle = path[path.index(d):] + [d]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if d not in state:
                visit(d)
        path.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)


def test_the_architecture_picture_shows_the_layers_as_the_rule_has_them():
    # docs/architecture.md's picture lists the layers top to bottom: LAYERS, reversed, with
    # controller and plant side by side
    doc = (ROOT / "docs" / "architecture.md").read_text()
    block = doc.split("layers, top to bottom", 1)[1].split("```", 1)[0]
    shown = [line.split()[0] for line in block.strip().splitlines()[1:]]
    rule = [lay for lay in reversed(LAYERS) if lay not in ("controller", "plant")]
    assert shown == ["hil.cli", "hil.formats", "hil.campaigns", "hil.runs", "hil.nodes", "hil.sim", "hil.can",
                     "controller", "blocks"]
    assert shown[:7] == rule[:7] and "controller | plant" in block and shown[-1] == rule[-1] == "blocks"


def test_the_layer_rule_catches_an_upward_import(tmp_path):
    # the checker itself must fail on a violation: a can-layer module importing a node
    f = tmp_path / "bad.py"
    f.write_text("from hil.nodes.ports import TxPort\n")
    assert "hil.nodes.ports" in _imports(f, top_level_only=False)
    assert _layer("hil.nodes.ports") not in LAYERS[: LAYERS.index("hil.can") + 1]


@pytest.mark.parametrize("argv", [["check", "upshifts", "launch"], ["scenarios"]])
def test_commands_that_only_read_files_do_not_load_numba_or_cantools(argv):
    code = ("import sys\nfrom hil.cli.main import main\n"
            f"rc = main({argv!r})\n"
            "heavy = [m for m in ('numba', 'cantools', 'can', 'matplotlib') if m in sys.modules]\n"
            "print('HEAVY', heavy)\nsys.exit(rc)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "HEAVY []" in r.stdout, r.stdout


def _long_signatures(tree: ast.AST, limit: int) -> list[str]:
    return [f"{n.name} ({len(n.args.posonlyargs) + len(n.args.args)})" for n in ast.walk(tree)
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))
            and len(n.args.posonlyargs) + len(n.args.args) > limit]


@pytest.mark.parametrize("module", sorted(m for m in MODULES if m.startswith("hil.")))
def test_no_function_in_hil_takes_more_than_ten_positional_arguments(module):
    # a long positional list is where arguments get swapped: group them (named tuples of
    # records where the function is compiled, dataclasses where it is Python)
    path = MODULES[module]
    assert _long_signatures(ast.parse(path.read_text(), str(path)), 10) == []


def test_the_signature_rule_catches_a_long_one():
    assert _long_signatures(ast.parse("def f(a, b, c, d, e, f, g, h, i, j, k): pass"), 10) == ["f (11)"]
