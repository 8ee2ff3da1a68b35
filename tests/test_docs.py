"""The docs site (issue 20): `make docs` builds it strict, and `make test` with it, so a broken
link or anchor fails there. Here: the hook that reads lists as GitHub does, and the README's
links, which the site includes as its home page."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def load_hooks():
    spec = importlib.util.spec_from_file_location("mkdocs_hooks", ROOT / "mkdocs_hooks.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_list_after_a_paragraph_line_gets_the_blank_line_python_markdown_needs():
    lists = load_hooks().github_lists
    assert lists("Text:\n- a\n- b\n") == "Text:\n\n- a\n- b\n"
    # a tight list's items and nested items are left alone
    assert lists("Text:\n\n- a\n  wrapped\n  - nested\n- b") == \
        "Text:\n\n- a\n  wrapped\n  - nested\n- b"
    # an item after an indented paragraph of a loose list resumes the list
    assert lists("- a\n\n  more of a\n- b") == "- a\n\n  more of a\n\n- b"
    # a wrapped line that starts with "3. " is no list (CommonMark: only "1." interrupts)
    assert lists("see Eq.\n3. and so on") == "see Eq.\n3. and so on"
    assert lists("steps:\n1. one\n2. two") == "steps:\n\n1. one\n2. two"
    # fenced code is not touched
    assert lists("```\ncode\n- not an item\n```") == "```\ncode\n- not an item\n```"


def test_the_readme_links_only_into_docs_and_each_target_exists():
    """The site's home page is the README (docs/index.md includes it, its links rewritten
    relative to docs/): a link outside docs/ would be a broken link there."""
    readme = (ROOT / "README.md").read_text()
    links = re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", readme)
    assert links
    for link in links:
        assert link.startswith("docs/"), link
        assert (ROOT / link).is_file(), link


def test_the_readme_first_screen_has_the_commands_a_picture_and_the_figures():
    first_screen = (ROOT / "README.md").read_text().split("## Documentation")[0]
    assert "make run" in first_screen and "make test" in first_screen
    assert len(re.findall(r"!\[[^]]*\]\(docs/[^)]+\.png\)", first_screen)) == 1
    assert "## Headline figures" in first_screen
    assert len(first_screen.splitlines()) < 60
