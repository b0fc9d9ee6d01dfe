"""handctl as a library: one version everywhere, type information shipped and complete, the API
reference's quick start the README's tested example."""

from __future__ import annotations

import ast
import importlib.metadata
import re
from pathlib import Path

import handctl as hc

ROOT = Path(__file__).resolve().parent.parent


def test_the_version_is_the_installed_one_and_the_changelog_s_newest():
    assert importlib.metadata.version("handctl") == hc.__version__
    changelog = (ROOT / "CHANGELOG.md").read_text(encoding="utf-8")
    # the newest version's heading, after the changes not yet released (``## Unreleased``)
    versions = [
        v for v in re.findall(r"^## (\S+)$", changelog, flags=re.MULTILINE) if v != "Unreleased"
    ]
    assert versions[0] == hc.__version__, versions


def test_the_package_says_it_is_typed():
    assert (Path(hc.__file__).parent / "py.typed").is_file()


def test_type_checkers_see_every_lazy_public_name_where_it_lives():
    """The TYPE_CHECKING imports of handctl/__init__.py name the same modules as its lazy
    table, re-exported (``X as X``), so ``hc.X`` has X's type, not Any."""
    tree = ast.parse(Path(hc.__file__).read_text(encoding="utf-8"))
    (block,) = [
        n for n in tree.body if isinstance(n, ast.If) and ast.unparse(n.test) == "TYPE_CHECKING"
    ]
    seen = {}
    for node in block.body:
        assert isinstance(node, ast.ImportFrom)
        for alias in node.names:
            assert alias.asname == alias.name, f"{alias.name} is not re-exported"
            seen[alias.name] = node.module
    assert seen == hc._LAZY


def test_the_api_reference_quick_start_takes_the_readme_s_example():
    """The docs hook puts the README's example (the one tests/test_readme.py runs) where
    docs/api/index.md asks for it, so the two cannot drift."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("mkdocs_hooks", ROOT / "docs" / "mkdocs_hooks.py")
    hooks = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(hooks)
    from test_readme import library_example

    page = (ROOT / "docs" / "api" / "index.md").read_text(encoding="utf-8")
    assert hooks.EXAMPLE_SLOT in page.splitlines()
    built = hooks.on_page_markdown(page, page=None)
    assert f"```python\n{library_example()}```" in built
