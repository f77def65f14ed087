"""The layers of README's Architecture are enforced: import-linter passes on the tree, and each
kind of import against the grain breaks it (checked on a copy of the packages)."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LINT = Path(sys.executable).parent / "lint-imports"
pytestmark = pytest.mark.skipif(not LINT.exists(), reason="import-linter is not installed")


def lint(root: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(LINT), "--no-cache"], cwd=root, capture_output=True, text=True,
                          timeout=300)


@pytest.fixture(scope="module")
def tree(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("layout")
    for pkg in ("soar_core", "soar_cli"):
        shutil.copytree(ROOT / pkg, root / pkg, ignore=shutil.ignore_patterns(
            "__pycache__", "paper_curves"))
    shutil.copy(ROOT / "pyproject.toml", root)
    return root


# (module that gains the import, the import, the contract it breaks)
BAD = [
    ("soar_core/learn/sac.py", "from soar_core.train import loop", "the layers"),
    ("soar_core/data/experts.py", "from soar_core.methods import METHODS", "the layers"),
    ("soar_core/report/stats.py", "import torch", "the report trains nothing"),
    ("soar_core/methods/rkl.py", "from soar_core.methods import gail", "methods never import"),
    ("soar_core/config.py", "import soar_cli.common", "soar_core never imports soar_cli"),
]


def test_the_tree_keeps_every_contract(tree: Path) -> None:
    res = lint(tree)
    assert res.returncode == 0, res.stdout[-3000:]
    assert "0 broken" in res.stdout


@pytest.mark.parametrize(("module", "line", "contract"), BAD, ids=[b[0] for b in BAD])
def test_an_import_against_the_grain_breaks_the_lint(tree: Path, module: str, line: str,
                                                     contract: str) -> None:
    path = tree / module
    original = path.read_text()
    path.write_text(original + f"\n{line}  # deliberately against the layers\n")
    try:
        res = lint(tree)
    finally:
        path.write_text(original)
    assert res.returncode != 0
    broken = res.stdout[res.stdout.index("Broken contracts"):]
    assert contract in broken, broken[:2000]
