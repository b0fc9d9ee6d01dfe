"""mkdocs hook: the sources as the installed package lays them out, for mkdocstrings.

In the checkout, ``handctl.sim`` and ``handctl.benchmarks`` are the folders ``sim/`` and
``benchmarks/`` beside ``handctl/`` (pyproject.toml maps them at install; the wheel puts them
inside ``handctl/``). The docs' Python handler reads the sources without importing them, so it
is given that layout: ``build/docs-src/handctl`` holds links to every entry of ``handctl/`` and
to the mapped folders, made before the build (``mkdocs.yml``: ``hooks``, ``paths``).
"""

from __future__ import annotations

import os
import re
import shutil
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
STAGE = ROOT / "build" / "docs-src" / "handctl"
#: subpackage -> its folder in the checkout (pyproject.toml's [tool.setuptools.package-dir])
MAPPED = {"sim": "sim", "benchmarks": "benchmarks", "urdf": "urdf"}


def on_startup(command: str, dirty: bool) -> None:  # noqa: ARG001 - mkdocs' hook signature
    if STAGE.exists():
        shutil.rmtree(STAGE)
    STAGE.mkdir(parents=True)
    for entry in (ROOT / "handctl").iterdir():
        if entry.name != "__pycache__":
            os.symlink(entry, STAGE / entry.name)
    for name, folder in MAPPED.items():
        os.symlink(ROOT / folder, STAGE / name)


def on_shutdown() -> None:
    shutil.rmtree(STAGE.parent)  # build/docs-src: nothing of the docs build stays in the tree
    if STAGE.parent.parent.is_dir() and not any(STAGE.parent.parent.iterdir()):
        STAGE.parent.parent.rmdir()  # build/ if the docs made it


#: the line of docs/api/index.md that the README's library example replaces
EXAMPLE_SLOT = "README_EXAMPLE"


def readme_example() -> str:
    """The README's library example (the one Python block that starts ``import handctl as hc``,
    which ``tests/test_readme.py`` runs), fenced."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(import handctl as hc\n.*?)```", text, flags=re.DOTALL)
    if len(blocks) != 1:
        raise ValueError(f"README.md has {len(blocks)} library examples, expected one")
    return f"```python\n{blocks[0]}```"


def on_page_markdown(markdown: str, page: object, **kwargs: object) -> str:
    lines = markdown.splitlines()
    if EXAMPLE_SLOT not in lines:
        return markdown
    return "\n".join(readme_example() if line == EXAMPLE_SLOT else line for line in lines)


#: a Sphinx role before inline code, as the docstrings write cross-references
#: (``:class:`HandModel```); the handler shows the code, the role is dropped
ROLE = re.compile(r":(?:class|func|meth|mod|data|attr|exc|obj):(?=<code>)")


def on_post_page(output: str, **kwargs: object) -> str:
    return ROLE.sub("", output)
