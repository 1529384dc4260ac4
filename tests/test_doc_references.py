"""What README.md and docs/ point at exists: every repository path they write, every `amt-hil`
command and option in their code, every relative Markdown link (and its #heading). A rename
that forgets the docs fails here, naming the file, the line and what is missing."""
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = sorted([ROOT / "README.md", *(ROOT / "docs").rglob("*.md")])
# the top-level folders a path may start with: a path written as hil/... is this repository's
TOP = ("controller", "plant", "hil", "blocks", "bench", "tests", "docs", ".ci")
PATH = re.compile(r"(?<![\w./-])((?:%s)/[\w.*/-]*[\w*/])" % "|".join(re.escape(t) for t in TOP))
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")
CODE_SPAN = re.compile(r"`([^`]+)`")
COMMAND = re.compile(r"(?<![\w-])amt-hil((?:\s+[^\s|;&]+)*)")


def _lines(path):
    for n, line in enumerate(path.read_text().splitlines(), 1):
        yield n, line


def _code(path):
    """(line number, text) of each code span and each line of a fenced block, shell comments cut."""
    fenced = False
    for n, line in _lines(path):
        if line.lstrip().startswith("```"):
            fenced = not fenced
            continue
        if fenced:
            yield n, re.sub(r"(^|\s)#.*$", "", line)
        else:
            for m in CODE_SPAN.finditer(line):
                yield n, m.group(1)


def _where(path, n):
    return f"{path.relative_to(ROOT) if path.is_relative_to(ROOT) else path}:{n}"


def _slug(heading):
    """GitHub's anchor of a Markdown heading."""
    s = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return s.replace(" ", "-")


def _anchors(path):
    return {_slug(line.lstrip("#")) for _, line in _lines(path) if re.match(r"#{1,6} ", line)}


def missing_paths(docs):
    missing = []
    for doc in docs:
        for n, line in _lines(doc):
            for m in PATH.finditer(line):
                p = m.group(1).rstrip(".")
                if "*" in p:
                    ok = any(ROOT.glob(p))
                else:
                    ok = (ROOT / p).exists()
                if not ok:
                    missing.append(f"{_where(doc, n)}: {p}")
    return missing


def broken_links(docs):
    missing = []
    for doc in docs:
        for n, line in _lines(doc):
            for m in LINK.finditer(line):
                target = m.group(1)
                if re.match(r"[a-z]+:", target):
                    continue  # https:, mailto:
                file, _, anchor = target.partition("#")
                dest = (doc.parent / file).resolve() if file else doc
                if not dest.exists():
                    missing.append(f"{_where(doc, n)}: {target}")
                elif anchor and dest.suffix == ".md" and anchor not in _anchors(dest):
                    missing.append(f"{_where(doc, n)}: {target} (no such heading)")
    return missing


def _options_of(parser):
    """{command path: set of option strings} for `amt-hil` and each (nested) subcommand."""
    import argparse

    out = {}

    def walk(p, path):
        out[path] = {s for a in p._actions for s in a.option_strings}
        for a in p._actions:
            if isinstance(a, argparse._SubParsersAction):
                for name, child in a.choices.items():
                    walk(child, (*path, name))

    walk(parser, ())
    return out


def wrong_commands(docs):
    from hil.cli.main import build_parser

    options = _options_of(build_parser())
    wrong = []
    for doc in docs:
        for n, code in _code(doc):
            for m in COMMAND.finditer(code):
                words = m.group(1).split()
                path = ()
                while words and (*path, words[0]) in options:
                    path = (*path, words.pop(0))
                if not path:
                    if words and not words[0].startswith("-") and re.fullmatch(r"[a-z][a-z0-9-]*", words[0]):
                        wrong.append(f"{_where(doc, n)}: amt-hil {words[0]}: no such command")
                    continue
                for w in words:
                    opt = w.split("=", 1)[0].rstrip(",.)")
                    if re.fullmatch(r"--[a-z][a-z0-9-]*", opt) and opt not in options[path]:
                        wrong.append(f"{_where(doc, n)}: amt-hil {' '.join(path)} {opt}: no such option")
    return wrong


def test_every_repository_path_the_docs_write_exists():
    assert missing_paths(DOCS) == []


def test_every_relative_markdown_link_and_its_heading_exists():
    assert broken_links(DOCS) == []


def test_every_amt_hil_command_and_option_the_docs_write_exists():
    assert wrong_commands(DOCS) == []


@pytest.mark.parametrize("check, text, found", [
    (missing_paths, "see hil/no_such_module.py and hil/nodes/runner.py", ["hil/no_such_module.py"]),
    (wrong_commands, "`amt-hil sim X --out O --no-such-option`", ["amt-hil sim --no-such-option: no such option"]),
    (wrong_commands, "```\namt-hil nosuchcommand  # amt-hil alsonot\n```", ["amt-hil nosuchcommand: no such command"]),
    (broken_links, "[x](no-such-file.md) [y](#probe)", ["no-such-file.md"]),
    (broken_links, "[x](#no-such-heading)", ["#no-such-heading (no such heading)"]),
])
def test_each_check_names_exactly_what_is_wrong(tmp_path, check, text, found):
    doc = tmp_path / "probe.md"
    doc.write_text(f"# Probe\n\n{text}\n")
    assert [p.split(": ", 1)[1] for p in check([doc])] == found
