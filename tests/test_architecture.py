"""The import direction of the architecture page, enforced by parsing every module's imports.

checks (argument checks) is imported by every layer and imports nothing of ours; envs and models
never import each other or the layers above; inference -> models; lfd -> models, inference, envs;
studies -> everything. pandas, seaborn and arviz are imported only in studies/ (and notebooks).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("checks", "models", "inference", "envs", "lfd", "studies")
# ``checks`` (argument checks, standard library only) is the one module every layer may import.
ALLOWED = {
    "checks": set(),
    "models": {"checks"},
    "envs": {"checks"},
    "inference": {"checks", "models"},
    "lfd": {"checks", "models", "inference", "envs"},
    "studies": {"checks", "models", "inference", "envs", "lfd"},
}
STUDIES_ONLY = {"pandas", "seaborn", "arviz"}


def imported_top_levels(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative imports stay inside the package
                continue
            if node.module:
                names.add(node.module.split(".")[0])
    return names


def package_files(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


@pytest.mark.parametrize("package", PACKAGES)
def test_package_imports_follow_architecture(package):
    files = package_files(package)
    assert files, f"package {package} has no modules"
    offences = []
    for path in files:
        imported = imported_top_levels(path)
        forbidden = (set(PACKAGES) - {package} - ALLOWED[package]) & imported
        if package != "studies":
            forbidden |= STUDIES_ONLY & imported
        if forbidden:
            offences.append(f"{path.relative_to(ROOT)} imports {sorted(forbidden)}")
    assert not offences, "\n".join(offences)


def test_no_relative_imports():
    """House style: absolute imports only."""
    offences = []
    for package in PACKAGES:
        for path in package_files(package):
            tree = ast.parse(path.read_text())
            if any(isinstance(n, ast.ImportFrom) and n.level for n in ast.walk(tree)):
                offences.append(str(path.relative_to(ROOT)))
    assert not offences, f"relative imports in {offences}"


def test_checker_catches_a_forbidden_import(tmp_path):
    """The parser sees both import forms, so the test above can fail."""
    bad = tmp_path / "bad.py"
    bad.write_text("import pandas as pd\nfrom envs.contexts import Context\n")
    assert imported_top_levels(bad) == {"pandas", "envs"}


def test_packages_import_from_any_directory(tmp_path):
    """After the README's set-up the packages are installed, so notebooks in notebooks/ (or any
    other directory) import them without sys.path edits."""
    import subprocess
    import sys

    code = "import envs, inference, lfd, models, studies; print(models.__file__)"
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, check=True
    )
    assert Path(out.stdout.strip()).parent == ROOT / "models"
