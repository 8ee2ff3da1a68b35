"""MkDocs hook: read the pages' lists as GitHub does.

The pages are written for GitHub, where a list may follow a paragraph line directly.
Python-Markdown starts a list (or resumes one after an indented paragraph, a table or a
figure inside an item) only after a blank line, and otherwise prints the items as text.
This inserts that blank line before such a column-0 item, outside fenced code, so the
sources stay as GitHub reads them.
"""

import re

ITEM = re.compile(r"([-*]|\d+\.) ")


def github_lists(markdown: str) -> str:
    out: list[str] = []
    fence = in_list = blank_since_item = False
    for line in markdown.split("\n"):
        if line.lstrip().startswith("```"):
            fence = not fence
        elif not fence and ITEM.match(line) and (in_list or not line[0].isdigit()
                                                  or line.startswith("1. ")):
            # (as in CommonMark, only "1." starts an ordered list inside a paragraph)
            # a tight list's next item needs nothing; a list's first item, or one after a
            # blank line inside the list (a loose list), needs the blank line
            if out and out[-1].strip() and (not in_list or blank_since_item):
                out.append("")
            in_list, blank_since_item = True, False
        elif not fence and line.strip() and not line[0].isspace():
            in_list = False
        elif not line.strip():
            blank_since_item = True
        out.append(line)
    return "\n".join(out)


def on_page_markdown(markdown: str, **kwargs: object) -> str:
    return github_lists(markdown)
