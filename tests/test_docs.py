"""Every Python block of the README and of the docs pages runs and its asserts hold."""

import pathlib
import re

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PAGES = ["README.md", *sorted(f"docs/{p.name}" for p in (ROOT / "docs").glob("*.md"))]


def _blocks():
    for page in PAGES:
        text = (ROOT / page).read_text()
        for i, code in enumerate(re.findall(r"```python\n(.*?)```", text, flags=re.S)):
            yield pytest.param(code, id=f"{page}#{i}")


@pytest.mark.parametrize("code", list(_blocks()))
def test_python_block_runs(code):
    exec(compile(code, "<doc block>", "exec"), {})


def test_linked_pages_exist():
    for page in ["README.md", *map(str, (ROOT / "docs").glob("*.md"))]:
        text = (ROOT / page).read_text()
        for target in re.findall(r"\]\(((?!https?:)[^)#]+)\)", text):
            assert (ROOT / pathlib.Path(page).parent / target).resolve().exists() or (
                ROOT / target
            ).exists(), f"{page} links to missing {target}"
