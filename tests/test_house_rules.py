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


def test_no_tracked_file_points_outside_the_repository() -> None:
    """A clone has only the repository: nothing may send a reader to the workspace's shared notes
    (what users need of them is in docs/field-and-camera.md)."""
    import subprocess

    root = PACKAGE.parent
    done = subprocess.run(["git", "-C", str(root), "ls-files"], capture_output=True, text=True)
    if done.returncode != 0:
        import pytest

        pytest.skip("not a git checkout")
    banned = ("../" + "shared", "/work/" + "shared", "reference" + "-notes", "reference" + " notes")
    offenders = []
    for rel in done.stdout.split("\n"):
        path = root / rel
        if not rel or not path.is_file():
            continue
        try:
            text = path.read_text(encoding="utf-8").lower()
        except UnicodeDecodeError:
            continue
        offenders += [f"{rel}: {b}" for b in banned if b in text]
    assert offenders == [], f"files pointing outside the repository: {offenders}"
