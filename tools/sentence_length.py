"""Words per sentence in a package's docstrings.

CI runs ``python tools/sentence_length.py sb3_eil --max-mean 15``.

The rule for a sentence:

- the prose of module, class and function docstrings counts; comments do not;
- ``:param:``, ``:return:``, ``:raises:`` and ``:type:`` fields are left out, with their
  indented continuation lines;
- doctest lines (``>>>``, ``...``) and indented literal blocks after ``::`` are left out;
- a sentence ends at ``.``, ``?`` or ``!`` before a space or the line's end (not after an
  abbreviation such as ``e.g.`` or ``eq.``), at a blank line and before a list item (``-``, ``*``,
  ``1.``);
- a word is a whitespace-separated token with a letter or a digit in it.
"""

from __future__ import annotations

import argparse
import ast
import re
import statistics
import sys
from collections.abc import Iterator
from pathlib import Path

FIELD = re.compile(r"^:(param|parameter|arg|return|returns|raises|raise|type|rtype)\b")
ITEM = re.compile(r"^([-*+]|\d+[.)])\s+")
ABBREVIATIONS = ("e.g.", "i.e.", "vs.", "eq.", "Eq.", "fig.", "Fig.", "cf.", "etc.")
END = re.compile("(?<=[.?!])" + "".join(f"(?<!{re.escape(a)})" for a in ABBREVIATIONS) + r"\s+")
WORD = re.compile(r"[A-Za-z0-9]")


def docstrings(path: Path) -> Iterator[str]:
    """Every module, class and function docstring of a file."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            text = ast.get_docstring(node)
            if text:
                yield text


def prose(text: str) -> list[str]:
    """The paragraphs of a docstring that count, one string each."""
    paragraphs: list[list[str]] = [[]]
    skip_indent: int | None = None  # inside a field or a literal block: skip lines indented past it
    literal_next = False
    for line in text.splitlines():
        stripped = line.strip()
        indent = len(line) - len(line.lstrip())
        if skip_indent is not None:
            if not stripped or indent > skip_indent:
                continue
            skip_indent = None
        if literal_next and stripped:
            literal_next = False
            if indent > 0 or stripped.startswith(">>>"):
                skip_indent = indent - 1
                continue
        if not stripped:
            paragraphs.append([])
            continue
        if FIELD.match(stripped):
            skip_indent = indent
            continue
        if stripped.startswith((">>>", "... ")) or stripped == "...":
            continue
        if ITEM.match(stripped):
            paragraphs.append([])
            stripped = ITEM.sub("", stripped)
        if stripped.endswith("::"):
            literal_next = True
            stripped = stripped[:-1]
        paragraphs[-1].append(stripped)
    return [" ".join(p) for p in paragraphs if p]


def sentences(text: str) -> list[str]:
    """A docstring's sentences, by the rule of this module's docstring."""
    return [s for paragraph in prose(text) for s in END.split(paragraph) if words(s)]


def words(sentence: str) -> int:
    return sum(1 for token in sentence.split() if WORD.search(token))


def measure(root: Path) -> list[tuple[Path, str]]:
    """Every sentence of every docstring in a file, or under a folder, with its file."""
    found = []
    for path in [root] if root.is_file() else sorted(root.rglob("*.py")):
        for text in docstrings(path):
            found.extend((path, s) for s in sentences(text))
    return found


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("roots", nargs="+", type=Path, help="package folders or files to read")
    parser.add_argument("--max-mean", type=float, help="fail if the mean words per sentence is above this")
    parser.add_argument("--longest", type=int, default=0, help="print this many longest sentences")
    args = parser.parse_args(argv)
    found = [item for root in args.roots for item in measure(root)]
    lengths = [words(s) for _, s in found]
    if not lengths:
        print("no docstring sentences")
        return 0
    mean = statistics.fmean(lengths)
    p90 = statistics.quantiles(lengths, n=10)[-1] if len(lengths) > 1 else mean
    print(f"{len(lengths)} sentences: {mean:.1f} words a sentence on average, {p90:.0f} at the 90th percentile")
    for path, sentence in sorted(found, key=lambda item: -words(item[1]))[: args.longest]:
        print(f"{words(sentence):4d}  {path}: {sentence}")
    if args.max_mean is not None and mean > args.max_mean:
        print(f"the mean is above {args.max_mean:g}: shorten the longest sentences (--longest 20 lists them)")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
