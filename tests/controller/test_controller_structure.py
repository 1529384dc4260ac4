"""The TCU's code stays lean: every state field is written and read by some law, and no
function in controller/ is longer than a screen (issue 26's "leaner TCU")."""
from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

from controller.tcu import TCU_DW

CONTROLLER = Path(__file__).resolve().parents[2] / "controller"
MAX_FUNCTION_LINES = 60


def _functions():
    for path in sorted(CONTROLLER.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef):
                yield f"{path.stem}.{node.name}", node


def _dw_field(node):
    """The field name of `dw["name"]`, else None."""
    if (isinstance(node, ast.Subscript) and isinstance(node.value, ast.Name) and node.value.id == "dw"
            and isinstance(node.slice, ast.Constant) and isinstance(node.slice.value, str)):
        return node.slice.value
    return None


def dw_readers_and_writers():
    """{field: function names} of the functions that read and that write each TCU_DW field;
    writing an element (`dw["kiss_buf"][i] = ...`) writes the field, `+=` reads and writes."""
    readers, writers = defaultdict(set), defaultdict(set)
    for fname, fn in _functions():
        # a local bound to an array field (`prev = dw["pl_prev"]`) writes the field through it
        alias = {n.targets[0].id: _dw_field(n.value) for n in ast.walk(fn)
                 if isinstance(n, ast.Assign) and len(n.targets) == 1 and isinstance(n.targets[0], ast.Name)
                 and _dw_field(n.value)}
        for node in ast.walk(fn):
            targets = []
            if isinstance(node, ast.Assign):
                targets = node.targets
            elif isinstance(node, ast.AugAssign):
                targets = [node.target]
                for t in (node.target, getattr(node.target, "value", None)):
                    if _dw_field(t):
                        readers[_dw_field(t)].add(fname)
            for t in targets:
                for el in (t.elts if isinstance(t, ast.Tuple) else [t]):
                    field = _dw_field(el)
                    if not field and isinstance(el, ast.Subscript):
                        inner = el.value
                        field = _dw_field(inner) or (alias.get(inner.id) if isinstance(inner, ast.Name) else None)
                    if field:
                        writers[field].add(fname)
            field = _dw_field(node)
            if field and isinstance(node.ctx, ast.Load):
                readers[field].add(fname)
    return readers, writers


def test_every_state_field_is_written_and_read_by_the_tcu():
    readers, writers = dw_readers_and_writers()
    table = {name: (sorted(readers[name]), sorted(writers[name])) for name in TCU_DW.names}
    dead = {name: rw for name, rw in table.items() if not rw[0] or not rw[1]}
    assert not dead, f"TCU_DW fields with no reader or no writer in controller/: {dead}"
    # the analysis sees what it must: the kiss buffer is written element by element
    assert "kiss.kiss_learn" in table["kiss_buf"][1] and "phases.enter_phase" in table["phase"][1]
    assert "plausibility.plausibility_step" in table["pl_prev"][1]  # through a local alias
    assert not set(readers) - set(TCU_DW.names) - {"loop_info"}, "dw fields read that TCU_DW lacks"


def test_no_function_in_the_controller_is_longer_than_a_screen():
    long = {name: fn.end_lineno - fn.lineno + 1 for name, fn in _functions()
            if fn.end_lineno - fn.lineno + 1 > MAX_FUNCTION_LINES}
    assert not long, long
