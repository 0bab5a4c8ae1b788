"""The workflow scripts are thin users of granpore's public API: no name starting with `_`
imported from granpore (module or member), no `sys.path` manipulation (the package is
installed; a script sees its sibling _common.py), no monkeypatching of a granpore module."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

WF = Path(__file__).resolve().parents[2] / "workflows"
SCRIPTS = sorted(WF.glob("*.py"))


def test_there_are_scripts():
    assert {"hostun_validation.py", "agm_sweep.py", "_common.py"} <= {p.name for p in SCRIPTS}


def _private(dotted: str) -> bool:
    return any(part.startswith("_") for part in dotted.split("."))


@pytest.mark.parametrize("path", SCRIPTS, ids=lambda p: p.name)
def test_only_public_granpore_names(path):
    tree = ast.parse(path.read_text())
    bad = []
    granpore_aliases = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and (
                node.module == "granpore" or node.module.startswith("granpore.")):
            if _private(node.module):
                bad.append(f"line {node.lineno}: from {node.module}")
            bad += [f"line {node.lineno}: {a.name} from {node.module}" for a in node.names
                    if a.name.startswith("_") and not a.name.startswith("__")]
            granpore_aliases |= {a.asname or a.name for a in node.names}
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] == "granpore":
                    if _private(a.name):
                        bad.append(f"line {node.lineno}: import {a.name}")
                    granpore_aliases.add(a.asname or a.name.split(".")[0])
    # no assignment into a granpore module (monkeypatching)
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign):
            for t in node.targets:
                if isinstance(t, ast.Attribute) and isinstance(t.value, ast.Name) \
                        and t.value.id in granpore_aliases:
                    bad.append(f"line {node.lineno}: assigns {t.value.id}.{t.attr}")
    assert not bad, f"{path.name}: " + "; ".join(bad)


@pytest.mark.parametrize("path", SCRIPTS, ids=lambda p: p.name)
def test_no_sys_path_manipulation(path):
    tree = ast.parse(path.read_text())
    calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call)
             and isinstance(n.func, ast.Attribute) and isinstance(n.func.value, ast.Attribute)
             and n.func.value.attr == "path" and isinstance(n.func.value.value, ast.Name)
             and n.func.value.value.id == "sys"]
    assert not calls, f"{path.name}: sys.path.{calls[0].func.attr} at line {calls[0].lineno}"
