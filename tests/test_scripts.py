"""Scripts are short calls into the package: none imports another script (DESIGN.md)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FOLDERS = ("scripts", "research")


def _imported_modules(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


def _is_script(path: Path) -> bool:
    return "__main__" in path.read_text()


@pytest.mark.parametrize("folder", FOLDERS)
def test_no_script_imports_another_script(folder: str) -> None:
    files = sorted((ROOT / folder).glob("*.py"))
    assert files
    scripts = {p.stem for folder in FOLDERS for p in (ROOT / folder).glob("*.py")
               if _is_script(p)}
    for path in files:
        wrong = _imported_modules(path) & scripts
        assert not wrong, f"{path.relative_to(ROOT)} imports the script(s) {sorted(wrong)}"
