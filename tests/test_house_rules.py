"""Rules of design.md that can be checked mechanically."""

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "omnilab"


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module.split(".")[0])
    return names


def test_rerun_is_imported_only_in_viz() -> None:
    offenders = [p.relative_to(PACKAGE) for p in PACKAGE.rglob("*.py")
                 if "rerun" in _imports(p) and "viz" not in p.relative_to(PACKAGE).parts]
    assert offenders == [], f"rerun imported outside omnilab/viz: {offenders}"


def test_no_mutable_module_level_config() -> None:
    """Module-level dicts, lists and sets (mutable shared state) are not allowed in the package."""
    offenders = []
    for p in PACKAGE.rglob("*.py"):
        tree = ast.parse(p.read_text())
        for node in tree.body:
            if isinstance(node, ast.Assign | ast.AnnAssign):
                value = node.value
                if isinstance(value, ast.Dict | ast.List | ast.Set | ast.DictComp | ast.ListComp | ast.SetComp):
                    offenders.append(f"{p.relative_to(PACKAGE)}:{node.lineno}")
    assert offenders == [], f"mutable module-level containers: {offenders}"
