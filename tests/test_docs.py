"""The documentation runs as written (issue 10, item 5).

Every fenced block of README.md and docs/*.md is an example that is executed:

- ```python blocks run in order, one interpreter per page (so a page reads like a notebook:
  later blocks use the names of earlier ones), in a fresh working directory, with the
  non-interactive matplotlib backend Agg. A block fails if it raises.
- Lines ``$ valrod ...`` of ```text / ```bash / ```console blocks run as commands in the
  same working directory (files one writes are there for the next). The lines after a
  command, up to the next ``$`` line, are its expected standard output; a block that shows
  none only has to exit 0. A ```text block marked ``output`` is the expected standard
  output of the python block before it.
- ```bash lines without ``$`` (installation, ``pip``) are set-up instructions and not run.

Output comparison (``same_output``): lines are compared after collapsing runs of blanks;
a shown line ``...`` stands for any number of lines; numbers are compared as numbers,
equal if they differ by at most one unit in the last printed digit, or by ``rtol`` relative
(default 1e-9), or both are within ``atol`` of zero (default 1e-9: round-off such as a
residual of 1.7e-12 or -1.7e-12); integers must match exactly; a number followed by the
word ``s`` is a time in seconds and not compared.

Markers in an HTML comment just before a block (invisible on a rendered page), for example
``<!-- doctest: slow -->``: ``slow`` (takes more than about 10 s: slow tier only),
``skip`` (not run; say why in the comment), ``output`` (see above), ``exit=N`` (expected exit
code of the block's commands, whose output is then stdout followed by stderr),
``rtol=X`` / ``atol=X`` (tolerances of that block), and ``pending-output``: the CLI is being
changed to one convention (issue 10, item 3); the command must still run and exit as
expected, but a different output is reported as an expected failure (xfail) until the
marker is removed.
"""

from __future__ import annotations

import functools
import json
import math
import os
import re
import shlex
import subprocess
import sys
import tempfile
import threading
from dataclasses import dataclass, field
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]

# written by another part of issue 10 (the branch-file format): linked before it is merged
PENDING_FILES = {"docs/file-format.md"}

BLOCK_TIMEOUT = 900.0  # seconds per block (a full `valrod reproduce` in the slow tier)
COMMAND_LANGUAGES = ("text", "bash", "console", "shell", "sh")
MARKER = re.compile(r"<!--\s*doctest:(.*?)-->", re.S)
FENCE = re.compile(r"^```\s*([\w+-]*)\s*$")
NUMBER = re.compile(r"(?<![\w.])[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?(?![\w.])")
SECONDS = re.compile(r"\s+s\b")


# ----------------------------------------------------------------------------- parsing
@dataclass
class Block:
    """One fenced block of a page: its language, text, first line (1-based) and markers."""

    page: Path
    index: int
    language: str
    text: str
    line: int
    markers: dict[str, str] = field(default_factory=dict)
    output: str | None = None  # expected stdout of a python block (the next ``output`` block)

    @property
    def key(self) -> str:
        return f"{self.page.relative_to(ROOT)}:{self.line}"

    @property
    def slow(self) -> bool:
        return "slow" in self.markers

    @property
    def commands(self) -> list[tuple[str, str]]:
        """(command line, expected output) of each ``$ `` line of a command block."""
        out: list[tuple[str, list[str]]] = []
        for line in self.text.splitlines():
            if line.startswith("$ "):
                out.append((line[2:].strip(), []))
            elif out:
                out[-1][1].append(line)
        return [(cmd, "\n".join(lines)) for cmd, lines in out]

    @property
    def runnable(self) -> bool:
        if "skip" in self.markers or "output" in self.markers:
            return False
        return self.language == "python" or (self.language in COMMAND_LANGUAGES and bool(self.commands))


def parse_markers(comment: str) -> dict[str, str]:
    """``slow, exit=2 rtol=1e-6`` -> {"slow": "", "exit": "2", "rtol": "1e-6"}; a ``skip``
    or ``pending-output`` marker keeps the rest of the comment as its reason."""
    words = comment.replace(",", " ").split()
    out: dict[str, str] = {}
    for k, w in enumerate(words):
        if w.startswith("("):
            break  # a remark for the reader: "slow (the path takes 10 s)"
        name, _, value = w.partition("=")
        if name in ("skip", "pending-output"):
            out[name] = " ".join(words[k + 1:])
            break
        out[name] = value
    return out


def parse_page(page: Path) -> list[Block]:
    """The fenced blocks of a markdown page, ``output`` blocks attached to their python block."""
    lines = page.read_text(encoding="utf-8").splitlines()
    blocks: list[Block] = []
    markers: dict[str, str] = {}
    i = 0
    while i < len(lines):
        line = lines[i]
        m = FENCE.match(line)
        if line.lstrip().startswith("<!--"):
            j = i
            while "-->" not in lines[j] and j + 1 < len(lines):
                j += 1
            found = MARKER.search("\n".join(lines[i:j + 1]))
            if found:
                markers = parse_markers(found.group(1))
            i = j + 1
            continue
        if m:
            j = i + 1
            while j < len(lines) and not lines[j].startswith("```"):
                j += 1
            block = Block(page, len(blocks), m.group(1).lower(), "\n".join(lines[i + 1:j]), i + 1, markers)
            if "output" in markers:
                previous = [b for b in blocks if b.language == "python"]
                if not previous:
                    raise ValueError(f"{block.key}: an output block needs a python block before it")
                previous[-1].output = block.text
            blocks.append(block)
            markers = {}
            i = j + 1
            continue
        if line.strip():
            markers = {}  # a marker applies to the block right after it only
        i += 1
    return blocks


# ----------------------------------------------------------------------------- comparison
def _unit(token: str) -> float:
    """One unit in the last printed digit of a number (0 for an integer: counts are exact)."""
    mantissa, _, exponent = token.lower().partition("e")
    if "." not in mantissa or mantissa.endswith("."):  # "3." ends a sentence
        return 0.0 if not exponent else 10.0 ** int(exponent)
    decimals = len(mantissa.split(".")[1])
    return 10.0 ** (int(exponent or 0) - decimals)


def _same_line(shown: str, got: str, rtol: float, atol: float) -> bool:
    def split(s: str) -> tuple[str, list[tuple[str, bool]]]:
        numbers = [(m.group(0), bool(SECONDS.match(s, m.end()))) for m in NUMBER.finditer(s)]
        return re.sub(r"\s+", " ", NUMBER.sub("#", s)).strip(), numbers

    text_a, nums_a = split(shown)
    text_b, nums_b = split(got)
    if text_a != text_b or len(nums_a) != len(nums_b):
        return False
    for (a, seconds), (b, _) in zip(nums_a, nums_b):
        if seconds:
            continue
        x, y = float(a), float(b)
        if _unit(a) == 0.0 and "e" not in a.lower():
            if x != y:
                return False
            continue
        close = abs(x - y) <= max(_unit(a) * (1 + 1e-9), rtol * abs(x))
        if not (close or (abs(x) <= atol and abs(y) <= atol)):
            return False
    return True


def same_output(shown: str, got: str, rtol: float = 1e-9, atol: float = 1e-9) -> bool:
    """True if ``got`` is the output ``shown`` in a doc (rules in the module docstring)."""
    a = [ln.rstrip() for ln in shown.strip("\n").splitlines()]
    b = [ln.rstrip() for ln in got.strip("\n").splitlines()]

    @functools.cache
    def match(i: int, j: int) -> bool:
        if i == len(a):
            return j == len(b)
        if a[i].strip() == "...":
            return any(match(i + 1, k) for k in range(j, len(b) + 1))
        return j < len(b) and _same_line(a[i], b[j], rtol, atol) and match(i + 1, j + 1)

    return match(0, 0)


# ----------------------------------------------------------------------------- running
DRIVER = r"""
import contextlib, io, json, sys, traceback
namespace = {"__name__": "__main__"}
for line in sys.stdin:
    msg = json.loads(line)
    out = io.StringIO()
    error = None
    try:
        with contextlib.redirect_stdout(out):
            exec(compile(msg["code"], msg["name"], "exec"), namespace)
    except BaseException:
        error = traceback.format_exc()
    sys.__stdout__.write(json.dumps({"stdout": out.getvalue(), "error": error}) + "\n")
    sys.__stdout__.flush()
"""


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(SRC) + os.pathsep + env.get("PYTHONPATH", "")
    env.update(MPLBACKEND="Agg", COLUMNS="80", NO_COLOR="1", TERM="dumb", PYTHONHASHSEED="0")
    return env


class Interpreter:
    """One python process per page that runs its blocks in a shared namespace."""

    def __init__(self, cwd: Path) -> None:
        self.proc = subprocess.Popen([sys.executable, "-c", DRIVER], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                                     cwd=cwd, env=_env())

    def run(self, code: str, name: str) -> tuple[str, str | None]:
        assert self.proc.stdin is not None and self.proc.stdout is not None
        timer = threading.Timer(BLOCK_TIMEOUT, self.proc.kill)
        timer.start()
        try:
            self.proc.stdin.write(json.dumps({"code": code, "name": name}) + "\n")
            self.proc.stdin.flush()
            reply = self.proc.stdout.readline()
        finally:
            timer.cancel()
        if not reply:
            return "", f"the interpreter died (timeout {BLOCK_TIMEOUT:g} s or crash) in {name}"
        msg = json.loads(reply)
        return msg["stdout"], msg["error"]

    def close(self) -> None:
        if self.proc.stdin is not None:
            self.proc.stdin.close()
        self.proc.wait(timeout=60)


def run_command(line: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    """Run ``valrod ARGS`` (no shell: pipes and redirections are refused) with this checkout."""
    if any(c in line for c in "|<>;&`"):
        raise ValueError(f"doc command {line!r}: no shell syntax in a tested example")
    argv = shlex.split(line)
    if argv[0] != "valrod":
        raise ValueError(f"doc command {line!r}: only valrod commands are run")
    return subprocess.run([sys.executable, "-m", "valrod.cli", *argv[1:]], capture_output=True,
                          text=True, cwd=cwd, env=_env(), timeout=BLOCK_TIMEOUT)


@dataclass
class Outcome:
    ok: bool
    message: str = ""
    output_differs: bool = False  # ran as expected, but printed something else


def _run_block(block: Block, python: Interpreter, cwd: Path) -> Outcome:
    rtol = float(block.markers.get("rtol") or 1e-9)
    atol = float(block.markers.get("atol") or 1e-9)
    if block.language == "python":
        out, error = python.run(block.text, f"<{block.key}>")
        if error:
            return Outcome(False, f"{block.key} raised:\n{error}")
        if block.output is not None and not same_output(block.output, out, rtol, atol):
            return Outcome(False, f"{block.key} printed\n{out}\ninstead of\n{block.output}", True)
        return Outcome(True)
    expected_exit = int(block.markers.get("exit") or 0)
    for cmd, shown in block.commands:
        p = run_command(cmd, cwd)
        if p.returncode != expected_exit:
            return Outcome(False, f"{block.key}: `{cmd}` exited {p.returncode} (expected {expected_exit})"
                                  f"\nstdout:\n{p.stdout}\nstderr:\n{p.stderr}")
        got = p.stdout if expected_exit == 0 else p.stdout + p.stderr
        if shown.strip() and not same_output(shown, got, rtol, atol):
            return Outcome(False, f"{block.key}: `{cmd}` printed\n{got}\ninstead of\n{shown}", True)
    return Outcome(True)


@functools.cache
def run_page(page: Path, with_slow: bool) -> dict[str, Outcome]:
    """Run the runnable blocks of a page in order (the slow ones only if ``with_slow``)."""
    cwd = Path(tempfile.mkdtemp(prefix="valrod-docs-"))
    python = Interpreter(cwd)
    results: dict[str, Outcome] = {}
    try:
        for block in parse_page(page):
            if block.runnable and (with_slow or not block.slow):
                results[block.key] = _run_block(block, python, cwd)
    finally:
        python.close()
    return results


def _examples() -> list[object]:
    params: list[object] = []
    for page in PAGES:
        for block in parse_page(page):
            if block.runnable:
                marks = [pytest.mark.slow] if block.slow else []
                params.append(pytest.param(block, marks=marks, id=block.key))
    return params


# ----------------------------------------------------------------------------- tests
@pytest.mark.parametrize("block", _examples())
def test_example_runs_as_written(block: Block) -> None:
    outcome = run_page(block.page, block.slow)[block.key]
    if not outcome.ok and outcome.output_differs and "pending-output" in block.markers:
        pytest.xfail(f"output pending the CLI convention of issue 10 ({block.markers['pending-output']})")
    assert outcome.ok, outcome.message


def test_every_page_has_examples_that_run() -> None:
    """The harness finds the examples (a parser that finds nothing would pass every page)."""
    counts = {p.name: sum(b.runnable for b in parse_page(p)) for p in PAGES}
    assert counts["README.md"] >= 3 and counts.get("tutorial.md", 0) >= 4, counts


LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_links_stay_in_the_repository(page: Path) -> None:
    """Relative links name files of this repository (a user's clone has them), never ../shared."""
    bad = []
    for target in LINK.findall(page.read_text(encoding="utf-8")):
        if re.match(r"[a-z]+:", target) or target.startswith("#"):
            continue
        path = (page.parent / target.split("#")[0]).resolve()
        rel = path.relative_to(ROOT).as_posix() if path.is_relative_to(ROOT) else None
        if rel is None or (not path.exists() and rel not in PENDING_FILES):
            bad.append(target)
    assert not bad, f"{page.name} links to files a clone does not have: {bad}"
    assert "../shared" not in page.read_text(encoding="utf-8")


def test_every_command_is_documented() -> None:
    from valrod.cli import main

    studies = (ROOT / "docs" / "studies.md").read_text(encoding="utf-8")
    missing = [name for name in main.commands if f"valrod {name}" not in studies]
    assert not missing, f"docs/studies.md does not describe: {missing}"


def test_import_valrod_is_light_and_reaches_every_submodule() -> None:
    code = ("import json, sys, valrod\n"
            "light = sorted(m for m in sys.modules if m.split('.')[0] in ('numba', 'scipy', 'matplotlib'))\n"
            "trace = valrod.paths.continuation.trace\n"
            "print(json.dumps({'light': light, 'trace': trace.__module__,"
            " 'studies': valrod.studies.twist_path.__module__}))")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=_env(), timeout=300)
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert out == {"light": [], "trace": "valrod.paths.continuation", "studies": "valrod.studies.loading"}


@pytest.mark.parametrize(("shown", "got", "same"), [
    ("Q = -0.3265847225", "Q = -0.3265847226", True),       # one unit in the last digit
    ("Q = -0.3265847225", "Q = -0.3265847245", False),      # twenty units
    ("T = -12.01874658", "T  =  -12.01874658", True),       # alignment only
    ("residual 1.7e-12", "residual -2.1e-12", True),        # both round-off
    ("5 Newton iterations", "6 Newton iterations", False),  # counts are exact
    ("227 points in 10.70 s", "227 points in 3.02 s", True),  # times are not compared
    ("stable", "unstable", False),
    ("a\n...\nz", "a\nb\nc\nz", True),
    ("a\n...\nz", "a\nb\nc", False),
    ("a\nb", "a\nb\nc", False),
])
def test_output_comparison(shown: str, got: str, same: bool) -> None:
    assert same_output(shown, got) is same


def test_markers_apply_to_the_next_block_only(tmp_path: Path) -> None:
    page = tmp_path / "page.md"
    page.write_text("<!-- doctest: slow -->\n```python\nx = 1\n```\n\ntext\n\n```python\ny = 2\n```\n"
                    "<!-- doctest: output -->\n```text\n2\n```\n<!-- doctest: skip needs a GPU -->\n"
                    "```bash\n$ valrod solve --st 2\n```\n")
    blocks = parse_page(page)
    assert [b.slow for b in blocks] == [True, False, False, False]
    assert blocks[1].output == "2" and not blocks[2].runnable
    assert blocks[3].markers == {"skip": "needs a GPU"} and not blocks[3].runnable
    assert parse_markers("slow (takes 10 s) exit=2") == {"slow": ""}
    assert math.isclose(float(NUMBER.findall("x = -1.5e-3")[0]), -1.5e-3)
