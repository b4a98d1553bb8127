"""The classical planners and the shield need no learning code: no torch and no SACHA imports at module level.

``import sb3_sacha`` itself loads SACHA (and torch), so importing ``sb3_sacha.baselines`` in a fresh interpreter
cannot show it; the modules' own import statements are read instead.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import sb3_sacha.baselines

BASELINES_DIR = Path(sb3_sacha.baselines.__file__).resolve().parent
#: modules a baseline must not import when it is imported (a function may, when it is called)
FORBIDDEN = ("torch", "sb3_sacha.sacha", "sb3_sacha.evaluation")


def module_level_imports(tree: ast.Module) -> list[str]:
    """Modules imported by the statements that run on import: the module body and its ``if`` / ``try`` blocks."""
    found: list[str] = []
    pending: list[ast.stmt] = list(tree.body)
    while pending:
        node = pending.pop()
        if isinstance(node, ast.Import):
            found += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            found.append(node.module or "")
        elif isinstance(node, (ast.If, ast.Try, ast.With)):
            pending += [child for child in ast.iter_child_nodes(node) if isinstance(child, ast.stmt)]
            for handler in getattr(node, "handlers", []):
                pending += handler.body
    return found


@pytest.mark.parametrize("path", sorted(BASELINES_DIR.glob("*.py")), ids=lambda path: path.name)
def test_baselines_import_no_learning_code(path):
    imports = module_level_imports(ast.parse(path.read_text(), str(path)))
    bad = [name for name in imports if any(name == f or name.startswith(f"{f}.") for f in FORBIDDEN)]
    assert not bad, f"{path.name} imports {bad} at module level"


def test_the_check_sees_imports():
    tree = ast.parse("import torch as th\ntry:\n    from sb3_sacha.sacha import SACHA\nexcept ImportError:\n    pass\n"
                     "def f():\n    import sb3_sacha.evaluation\n")
    assert sorted(module_level_imports(tree)) == ["sb3_sacha.sacha", "torch"]


def test_moved_name_still_importable():
    from sb3_sacha.baselines.shield import sacha_action_probabilities
    from sb3_sacha.evaluation.policies import sacha_action_probabilities as moved

    assert sacha_action_probabilities is moved
