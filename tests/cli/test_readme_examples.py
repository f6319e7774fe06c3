"""Every `melange ...` example in README.md's fenced code blocks runs as written.

The commands run in README order in one fresh folder laid out as a clone's root (copies of
``sample_data/`` and ``config/``, and ``../shared`` beside it where this project's real data
are), through click's CliRunner with the shell's word splitting, comments, line continuations
and globs; nothing in a command is substituted. A trailing ``# slow:`` marks a command for
``make test-slow``, ``# needs: realdata`` one that runs only where ``../shared/realdata`` is.
"""

from __future__ import annotations

import glob
import re
import shlex
import shutil
from dataclasses import dataclass
from pathlib import Path

import click
import pytest
from click.testing import CliRunner

from melange_cli.cli import cli
from tests.conftest import REALDATA, ROOT, SAMPLE

README = ROOT / "README.md"
SHELL_ONLY = re.compile(r"[$`|;&<>]")  # what a command would need a real shell for
SLOW = re.compile(r"#\s*slow\b")
REAL = re.compile(r"#\s*needs:\s*realdata\b")


@dataclass(frozen=True)
class Example:
    line: int  # 1-based line of README.md where the command starts
    text: str  # as written, continuation lines joined with their backslashes

    @property
    def slow(self) -> bool:
        return bool(SLOW.search(self.comment))

    @property
    def realdata(self) -> bool:
        return bool(REAL.search(self.comment))

    @property
    def comment(self) -> str:
        return split_comment(self.text)[1]

    def argv(self) -> list[str]:
        """The words bash would pass to ``melange`` (comments dropped, globs expanded in the
        current folder), without the leading ``melange``."""
        words = shlex.split(self.text.replace("\\\n", " "), comments=True)
        assert words[0] == "melange", self
        out = []
        for w in words[1:]:
            hits = sorted(glob.glob(w)) if any(c in w for c in "*?[") else []
            out += hits or [w]
        return out


def split_comment(text: str) -> tuple[str, str]:
    """(code, comment) of a shell command: the comment starts at the first ``#`` that begins a
    word outside quotes, as in bash."""
    quote = None
    for i, c in enumerate(text):
        if quote:
            quote = None if c == quote else quote
        elif c in "'\"":
            quote = c
        elif c == "#" and (i == 0 or text[i - 1].isspace()):
            return text[:i], text[i:]
    return text, ""


def readme_examples(text: str) -> list[Example]:
    """The ``melange`` commands of the fenced code blocks of ``text``, in order."""
    examples, fenced, current, start = [], False, None, 0
    for i, line in enumerate(text.splitlines(), 1):
        if line.lstrip().startswith("```"):
            fenced, current = not fenced, None
            continue
        if not fenced:
            continue
        if current is not None:
            current.append(line)
        elif line.lstrip().startswith("melange ") or line.strip() == "melange":
            current, start = [line.strip()], i
        if current is not None and not line.rstrip().endswith("\\"):
            examples.append(Example(start, "\n".join(current)))
            current = None
    return examples


EXAMPLES = readme_examples(README.read_text(encoding="utf-8"))


def clone_root(tmp_path: Path) -> Path:
    """A folder laid out as a clone's root: sample_data/ and config/ copied, ../shared linked
    to this project's real data where present."""
    root = tmp_path / "clone"
    root.mkdir()
    shutil.copytree(ROOT / "sample_data", root / "sample_data")
    shutil.copytree(ROOT / "config", root / "config")
    if REALDATA.is_dir():
        (tmp_path / "shared").symlink_to(REALDATA.parent, target_is_directory=True)
    return root


def run_examples(examples: list[Example], root: Path, monkeypatch) -> None:
    monkeypatch.chdir(root)
    runner = CliRunner()
    for ex in examples:
        assert not SHELL_ONLY.search(split_comment(ex.text)[0]), (
            f"README.md:{ex.line}: uses the shell beyond words, globs and comments: {ex.text}")
        r = runner.invoke(cli, ex.argv(), prog_name="melange")
        assert r.exit_code == 0, f"README.md:{ex.line}: {ex.text}\n-> exit {r.exit_code}:\n{r.output}"


def test_the_readme_has_the_examples_we_expect():
    names = [ex.argv()[0] if ex.argv() else "" for ex in EXAMPLES]
    for cmd in ("register", "profile", "thickness", "force", "run", "timeseries", "catalog",
                "summarize", "check-config", "synth", "termini-from-positions", "templates",
                "simulate"):
        assert cmd in names, cmd
    assert any(ex.slow for ex in EXAMPLES) and any(ex.realdata for ex in EXAMPLES)
    assert "--time" in next(ex.text for ex in EXAMPLES if "--time" in ex.text)


@pytest.mark.skipif(not (SAMPLE / "truth.json").exists(), reason="no sample scene")
def test_readme_examples_run_as_written(tmp_path, monkeypatch):
    todo = [ex for ex in EXAMPLES if not ex.slow and (REALDATA.is_dir() or not ex.realdata)]
    run_examples(todo, clone_root(tmp_path), monkeypatch)
    root = tmp_path / "clone"
    for out in ("reg.json", "profile.nc", "profile.png", "thick.json", "records/2019-06-15",
                "records/low_tide/force.json", "scan_profile.nc", "z0.csv", "z0.png",
                "catalog.csv", "summary.csv", "fig7b.png", "small_demo.toml"):
        assert (root / out).exists(), out
    assert (root / "jakobshavn_termini.geojson").exists() == REALDATA.is_dir()


def test_a_failing_example_is_reported_with_its_readme_line(tmp_path, monkeypatch):
    bad = readme_examples("```\nmelange thickness --z0 5 \\\n    --json\nmelange force nothing.json"
                          "   # a file that is not there\n```\n")
    assert [ex.line for ex in bad] == [2, 4] and bad[1].comment == "# a file that is not there"
    with pytest.raises(AssertionError, match="README.md:4: melange force nothing.json"):
        run_examples(bad, tmp_path, monkeypatch)


@pytest.mark.slow
@pytest.mark.skipif(not (SAMPLE / "truth.json").exists(), reason="no sample scene")
def test_readme_slow_examples_run_as_written(tmp_path, monkeypatch):
    """The simulator's examples (minutes), after every other example they may build on."""
    todo = [ex for ex in EXAMPLES if REALDATA.is_dir() or not ex.realdata]
    run_examples(todo, clone_root(tmp_path), monkeypatch)


# --------------------------------------------------------------------------- inline synopses
INLINE = re.compile(r"`(melange [^`]+)`")


def _command(words: list[str]) -> tuple[click.Command, list[str]]:
    """The (sub)command ``words`` name, and the words after it."""
    cmd: click.Command = cli
    rest = list(words)
    while isinstance(cmd, click.Group) and rest and rest[0] in cmd.list_commands(None):
        cmd = cmd.get_command(None, rest.pop(0))
    return cmd, rest


def test_inline_synopses_name_real_commands_and_options():
    """The README's inline `melange ...` synopses (with placeholders, not run) name commands
    and options that exist."""
    text = README.read_text(encoding="utf-8").replace("\n", " ")
    found = INLINE.findall(text)
    assert len(found) >= 5
    for synopsis in found:
        words = synopsis.split()[1:]
        if words and words[0].isupper():  # `melange COMMAND --help`
            continue
        cmd, rest = _command(words)
        assert cmd is not cli or not words or words[0].startswith("-"), synopsis
        opts = {"--help"} | {o for p in cmd.params for o in (*p.opts, *p.secondary_opts)}
        for w in rest:
            flag = w.strip("[]|").split("=", 1)[0]
            if flag.startswith("--"):
                assert flag in opts, (synopsis, flag)
