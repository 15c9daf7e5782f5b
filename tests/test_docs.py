"""Every Python block of README.md and docs/*.md runs as pasted, so the docs cannot drift.

The convention for doc writers:

- Each ```python block is a script on its own: it runs in a fresh interpreter, in an empty
  temporary folder (files it writes land there), with ``SDL_VIDEODRIVER=offscreen`` and one
  torch thread, and must finish within 30 s on 2 cores. So it imports what it uses and makes
  the env, model or observation it needs; train on a small budget that still shows the call
  (``learn(n_iterations=2)``).
- ``<!-- continues -->`` on the line right before the fence: the block runs after the file's
  previous Python block (and what that one continues), as one script, and the test id is the
  last block's line. Use it only where a reader pastes both in one session.
- ``<!-- no-run: reason -->`` on the line right before the fence: not run, and the reason says
  why (interactive, a placeholder path, a long training run). Use it sparingly.

Test ids are ``file:line`` of the opening fence. The parser is CommonMark's (markdown-it-py,
which rich, a core dependency, brings), so fences inside lists and ``~~~`` fences count too.

Every Python block also pastes into Python 3.11's interactive interpreter, line by line as a
reader pastes it (checked with ``code.InteractiveConsole``, compiling each statement, running
none): a blank line ends an indented block there, so classes and functions have none inside,
and a top-level line after an indented block follows a blank line.

The ```bash blocks of docs/benchmarks.md run as written, in order, in an empty folder: each line
runs, unless it ends with a ``# example...`` comment (a long run, a cluster: shown, not run).
"""

from __future__ import annotations

import code as repl
import os
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest
from markdown_it import MarkdownIt
from markdown_it.token import Token

ROOT = Path(__file__).resolve().parents[1]
DOC_FILES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
TIMEOUT_S = 30
CONTINUES = "<!-- continues -->"
NO_RUN = re.compile(r"<!--\s*no-run:(?P<reason>.*?)-->", re.DOTALL)
# any comment that looks like one of the two markers, to catch misspelt or misplaced ones
MARKER_LIKE = re.compile(r"<!--\s*(no.?run|continu)", re.IGNORECASE)


def is_python_fence(token: Token) -> bool:
    return token.type == "fence" and token.info.split()[:1] == ["python"]


@dataclass(frozen=True)
class Block:
    """One ```python block: where it starts, its code, and the marker right before it."""

    line: int  # 1-based line of the opening fence
    code: str
    no_run: str | None = None  # the reason, when marked no-run
    continues: bool = False


def parse_blocks(text: str) -> list[Block]:
    """The Python blocks of a markdown text, with their markers.

    :param text: the markdown source.
    :return: the blocks in order.
    :raises ValueError: on a marker that is not on the line right before a Python fence, a no-run
        without a reason, or a block that continues nothing runnable.
    """
    tokens = MarkdownIt("commonmark").parse(text)
    blocks: list[Block] = []
    marker = None  # the html_block token of a marker waiting for its fence
    for token in tokens:
        if marker is not None and not (is_python_fence(token) and token.map[0] == marker.map[1]):
            raise ValueError(
                f"line {marker.map[0] + 1}: {marker.content.strip()!r} must be on the line right before a ```python fence"
            )
        if token.type == "html_block" and MARKER_LIKE.match(token.content.strip()):
            marker = token
            continue
        if is_python_fence(token):
            line = token.map[0] + 1
            comment = marker.content.strip() if marker is not None else ""
            no_run = NO_RUN.fullmatch(comment)
            if comment and not no_run and comment != CONTINUES:
                raise ValueError(f"line {line}: unknown marker {comment!r}; use {CONTINUES} or <!-- no-run: reason -->")
            if no_run and not no_run["reason"].strip():
                raise ValueError(f"line {line}: <!-- no-run: --> needs a reason")
            if comment == CONTINUES and (not blocks or blocks[-1].no_run is not None):
                raise ValueError(f"line {line}: {CONTINUES} needs a runnable Python block before it in the same file")
            blocks.append(
                Block(line, token.content, no_run["reason"].strip() if no_run else None, comment == CONTINUES)
            )
        marker = None
    if marker is not None:
        raise ValueError(f"line {marker.map[0] + 1}: {marker.content.strip()!r} is not followed by a ```python fence")
    return blocks


def scripts(blocks: list[Block]) -> list[tuple[int, str | None, str]]:
    """What runs: ``(line, no-run reason, code)`` per block, a continuing block's code prefixed with its chain.

    :param blocks: the blocks of one file, from :func:`parse_blocks`.
    """
    out: list[tuple[int, str | None, str]] = []
    chain = ""
    for block in blocks:
        chain = chain + block.code if block.continues else block.code
        out.append((block.line, block.no_run, chain))
    return out


def doc_params() -> list:
    """One ``pytest.param`` per Python block of the docs, id ``file:line``, no-run blocks skipped."""
    params = []
    for path in DOC_FILES:
        name = path.relative_to(ROOT).as_posix()
        for line, reason, code in scripts(parse_blocks(path.read_text(encoding="utf-8"))):
            marks = [pytest.mark.skip(reason=f"no-run: {reason}")] if reason is not None else []
            params.append(pytest.param(code, id=f"{name}:{line}", marks=marks))
    return params


def test_parse_blocks_markers_and_chains():
    text = (
        "# t\n\n```python\na = 1\n```\n\n<!-- continues -->\n```python\nb = a\n```\n"
        "<!-- no-run: opens a window -->\n```python\nwindow()\n```\n\n```bash\nls\n```\n"
    )
    blocks = parse_blocks(text)
    assert blocks == [
        Block(3, "a = 1\n"),
        Block(8, "b = a\n", continues=True),
        Block(12, "window()\n", no_run="opens a window"),
    ]
    assert scripts(blocks) == [(3, None, "a = 1\n"), (8, None, "a = 1\nb = a\n"), (12, "opens a window", "window()\n")]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            "<!-- no-run: x -->\n\n```python\npass\n```\n",
            "line 1: '<!-- no-run: x -->' must be on the line right before",
        ),
        ("<!-- no-run: -->\n```python\npass\n```\n", "line 2: <!-- no-run: --> needs a reason"),
        ("<!-- continues -->\n```python\npass\n```\n", "line 2: <!-- continues --> needs a runnable Python block"),
        ("<!-- continue -->\n```python\npass\n```\n", "line 2: unknown marker '<!-- continue -->'"),
        ("<!-- no-run: x -->\n```bash\nls\n```\n", "line 1: '<!-- no-run: x -->' must be on the line right before"),
        ("text\n\n<!-- no-run: x -->\n", "line 3: '<!-- no-run: x -->' is not followed by a ```python fence"),
    ],
)
def test_parse_blocks_refuses_a_misplaced_marker(text: str, message: str):
    with pytest.raises(ValueError, match=re.escape(message)):
        parse_blocks(text)


@pytest.mark.slow
@pytest.mark.parametrize("code", doc_params())
def test_doc_block_runs(code: str, tmp_path: Path):
    env = {
        **os.environ,
        "SDL_VIDEODRIVER": "offscreen",
        "MPLBACKEND": "Agg",
        # one torch thread (torch reads OMP_NUM_THREADS at import)
        "OMP_NUM_THREADS": "1",
    }
    script = tmp_path / "block.py"
    script.write_text(code, encoding="utf-8")
    try:
        result = subprocess.run(
            [sys.executable, str(script)], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=TIMEOUT_S
        )
    except subprocess.TimeoutExpired as error:
        stderr = error.stderr.decode(errors="replace") if isinstance(error.stderr, bytes) else error.stderr or ""
        pytest.fail(f"the block ran over {TIMEOUT_S} s; shrink its budget or mark it no-run\n{stderr}", pytrace=False)
    if result.returncode != 0:
        pytest.fail(f"the block failed (exit status {result.returncode}):\n{result.stderr}", pytrace=False)


class PasteConsole(repl.InteractiveConsole):
    """The interactive interpreter's reading of pasted lines (``codeop``, as the REPL's), compiling
    each complete statement and running none: the syntax errors a paste would raise."""

    def __init__(self) -> None:
        super().__init__()
        self.errors: list[str] = []
        self.where = 0

    def runcode(self, code: object) -> None:  # compiled, not run
        pass

    def showsyntaxerror(self, filename: str | None = None, **kwargs: object) -> None:
        error = sys.exc_info()[1]
        self.errors.append(f"line {self.where}: {type(error).__name__}: {getattr(error, 'msg', error)}")


def paste_errors(block: Block) -> list[str]:
    """The syntax errors of pasting ``block`` into the REPL, line by line (doc line numbers)."""
    console = PasteConsole()
    for offset, line in enumerate(block.code.splitlines(), start=1):
        console.where = block.line + offset
        console.push(line)
    console.push("")  # the reader's Enter after the paste
    return console.errors


def test_paste_errors_finds_the_blank_line_inside_a_class_and_the_missing_one_after_a_loop():
    assert paste_errors(Block(1, "class A:\n    x = 1\n\n    y = 2\n")) == [
        "line 5: IndentationError: unexpected indent"
    ]
    assert paste_errors(Block(1, "for i in []:\n    pass\nprint(1)\n")) == ["line 4: SyntaxError: invalid syntax"]
    assert paste_errors(Block(1, "class A:\n    x = 1\n    y = 2\n\nprint(A.y)\n")) == []


@pytest.mark.parametrize("path", DOC_FILES, ids=lambda path: path.relative_to(ROOT).as_posix())
def test_every_python_block_pastes_into_the_repl(path: Path):
    errors = [
        f"{path.relative_to(ROOT).as_posix()} {error}"
        for block in parse_blocks(path.read_text(encoding="utf-8"))
        for error in paste_errors(block)
    ]
    assert errors == []


BENCHMARKS = ROOT / "docs" / "benchmarks.md"


def shell_lines(text: str) -> list[list[str]]:
    """The commands of the ```bash blocks that run (not marked ``# example``), split as the shell does."""
    commands = []
    for token in MarkdownIt("commonmark").parse(text):
        if token.type == "fence" and token.info.split()[:1] == ["bash"]:
            for line in token.content.splitlines():
                comment = line.partition("#")[2].strip()
                words = shlex.split(line, comments=True)
                if words and not comment.startswith("example"):
                    commands.append(words)
    return commands


def test_the_benchmark_commands_that_run_are_quick_and_read_only_what_an_earlier_one_wrote():
    written: set[str] = set()
    commands = shell_lines(BENCHMARKS.read_text(encoding="utf-8"))
    assert commands, "no bash line runs in docs/benchmarks.md"
    for words in commands:
        assert words[:2] == ["sb3-eil", "benchmark"], f"{shlex.join(words)}: not a benchmark command"
        if words[2:3] == ["report"]:
            assert words[3] in written, f"{shlex.join(words)}: reads a folder no earlier line wrote"
            continue
        assert "--quick" in words, f"{shlex.join(words)}: a long run: mark it # example"
        results = words[words.index("--results") + 1] if "--results" in words else "benchmark_results"
        written.add(results)


@pytest.mark.slow
def test_the_benchmark_commands_run_as_written_in_order(tmp_path: Path, monkeypatch):
    from sb3_eil import cli

    monkeypatch.chdir(tmp_path)
    for words in shell_lines(BENCHMARKS.read_text(encoding="utf-8")):
        cli.main(words[1:] if words[2:3] == ["report"] else [*words[1:], "--no-progress"])
        results = words[3] if words[2:3] == ["report"] else words[words.index("--results") + 1]
        assert (tmp_path / results / "report" / "report.md").is_file(), shlex.join(words)
