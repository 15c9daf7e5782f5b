"""The docstring measure CI runs (tools/sentence_length.py): its rule for a sentence, by hand."""

from __future__ import annotations

import importlib.util
from pathlib import Path

TOOL = Path(__file__).resolve().parents[1] / "tools" / "sentence_length.py"
spec = importlib.util.spec_from_file_location("sentence_length", TOOL)
assert spec and spec.loader
sentence_length = importlib.util.module_from_spec(spec)
spec.loader.exec_module(sentence_length)

DOCSTRING = """Label an episode by its takeovers.

The last steps before a takeover are bad; the rest are good. Is eq. (14) e.g. right?

- a list item ends the sentence before it
- 1.5 counts as a word

:param episode: the flags, and this line
    and its continuation are left out
:return: left out too

Example::

    label(x)  # a literal block is left out

>>> label(1)
"""


def test_sentences_follow_the_rule() -> None:
    assert sentence_length.sentences(DOCSTRING) == [
        "Label an episode by its takeovers.",
        "The last steps before a takeover are bad; the rest are good.",
        "Is eq. (14) e.g. right?",
        "a list item ends the sentence before it",
        "1.5 counts as a word",
        "Example:",
    ]
    assert [sentence_length.words(s) for s in sentence_length.sentences(DOCSTRING)] == [6, 12, 5, 8, 5, 1]


def test_the_threshold_fails_a_long_file(tmp_path: Path) -> None:
    long = tmp_path / "long.py"
    long.write_text('"""' + " ".join(["word"] * 20) + '."""\n\ndef f():\n    """Short one."""\n')
    assert sentence_length.main([str(long), "--max-mean", "10"]) == 1  # (20 + 2) / 2 = 11 words
    assert sentence_length.main([str(long), "--max-mean", "11"]) == 0


def test_one_sentence_or_none_is_measured(tmp_path: Path) -> None:
    one = tmp_path / "one.py"
    one.write_text('"""One short sentence."""\n')
    empty = tmp_path / "empty.py"
    empty.write_text("x = 1\n")
    assert sentence_length.main([str(one), "--max-mean", "3"]) == 0
    assert sentence_length.main([str(empty), "--max-mean", "3"]) == 0


def test_the_package_keeps_the_mean_ci_allows() -> None:
    root = TOOL.parents[1]
    line = next(
        line for line in (root / ".ci/run").read_text().splitlines() if line.startswith("python tools/sentence")
    )
    threshold = line.split("--max-mean")[1].split()[0]
    assert threshold == "15"
    assert sentence_length.main([str(root / "sb3_eil"), "--max-mean", threshold]) == 0
