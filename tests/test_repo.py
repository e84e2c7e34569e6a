"""The repository as a reader gets it: every document a file names is in it, no file points to
notes outside it, and its licence and citation file are what they say (issue 33)."""
import ast
import io
import os
import re
import subprocess
import tokenize

import pytest

from helpers import ROOT

TEXT_SUFFIXES = (".py", ".sh", ".md", ".txt", ".cff", ".cfg", ".toml", ".yml", ".yaml")
# Names of what the repository must not point to, split so that this file does not name them itself.
OUTSIDE = ("DESIGN" + ".md", "../" + "shared", "/work/" + "shared")
MD_LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
# A document path: a *.md file, or a path under docs/ (dots, dashes and slashes inside, not at its end);
# not one built from a shell variable ($DIR/x.md, ${DIR}/x.md).
DOC_PATH = re.compile(r"(?<![\w./${}-])(?:[\w][\w./-]*\.md(?![\w-])|docs/[\w./-]*\w)")
URL_BEFORE = re.compile(r"[a-z]+://\S*$")
# What a command writes (`--out new.md`, `> new.md`) need not exist yet.
DESTINATION_BEFORE = re.compile(r"(--[\w-]+[ =]|>\s*)$")


def in_a_venv(path, root=ROOT):
    """Whether path lies in a virtual environment kept inside the checkout (a folder holding
    pyvenv.cfg, whatever its name): installed packages are not the repository's files."""
    parts = path.split("/")[:-1]
    return any(os.path.isfile(os.path.join(root, *parts[:i], "pyvenv.cfg")) for i in range(1, len(parts) + 1))


def repo_files():
    """The repository's text files: tracked, and new ones git does not ignore (not yet committed)."""
    try:
        out = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                             capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    files = sorted({f for f in out.splitlines() if os.path.isfile(os.path.join(ROOT, f)) and not in_a_venv(f)})
    return [f for f in files if f.endswith(TEXT_SUFFIXES) or "." not in os.path.basename(f)]


def read(path):
    try:
        with open(os.path.join(ROOT, path), encoding="utf-8") as f:
            return f.read()
    except UnicodeDecodeError:
        return None


def python_prose(path, text):
    """What a .py file says to a reader: its comments and string literals; in tests/, its comments and
    docstrings only (a test's string literals may name files that must not exist)."""
    tokens = list(tokenize.generate_tokens(io.StringIO(text).readline))
    parts = [t.string for t in tokens if t.type == tokenize.COMMENT]
    if path.startswith("tests/"):
        nodes = [n for n in ast.walk(ast.parse(text))
                 if isinstance(n, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))]
        parts += [d for d in map(ast.get_docstring, nodes) if d]
    else:
        parts += [t.string for t in tokens if t.type == tokenize.STRING]
    return "\n".join(parts)


def named_documents(path, text):
    """(what the file names, where it resolves to) for each document path it mentions: the targets of
    Markdown links (relative to the file; anchors dropped) and *.md or docs/ paths in its prose
    (relative to the repository root or to the file)."""
    here = os.path.dirname(path)
    found = []
    if path.endswith(".md"):
        for target in MD_LINK.findall(text):
            if re.match(r"[a-z]+:|#", target):  # a URL, mailto: or an anchor of this page
                continue
            found.append((target, [os.path.join(here, target.split("#")[0])]))
    prose = python_prose(path, text) if path.endswith(".py") else text
    if path.endswith(".md"):
        prose = MD_LINK.sub(lambda m: m.group(0).split("](")[0] + "]", prose)  # the link texts, checked above
    for m in DOC_PATH.finditer(prose):
        before = prose[:m.start()].rsplit("\n", 1)[-1]
        if URL_BEFORE.search(before) or DESTINATION_BEFORE.search(before):
            continue
        name = m.group(0).rstrip(".")
        found.append((name, [name, os.path.join(here, name)]))
    return found


def test_a_virtual_environment_in_the_checkout_is_not_the_repositorys(tmp_path):
    """.venv/ and venv/ are ignored by git, and a venv of any other name (pyvenv.cfg in it) is
    left out of the files these tests read."""
    ignored = subprocess.run(["git", "check-ignore", ".venv/lib/site.py", "venv/bin/activate", "env/x.md"],
                             cwd=ROOT, capture_output=True, text=True).stdout.split()
    assert ignored == [".venv/lib/site.py", "venv/bin/activate", "env/x.md"]
    (tmp_path / "mine" / "lib").mkdir(parents=True)
    (tmp_path / "mine" / "pyvenv.cfg").write_text("home = /usr/bin\n")
    assert in_a_venv("mine/lib/METADATA.md", tmp_path) and in_a_venv("mine/x.md", tmp_path)
    assert not in_a_venv("docs/design.md", tmp_path) and not in_a_venv("README.md", tmp_path)


def test_every_document_a_file_names_exists():
    missing = []
    for path in repo_files():
        text = read(path)
        if text is None:
            continue
        for name, candidates in named_documents(path, text):
            if not any(os.path.exists(os.path.join(ROOT, os.path.normpath(c))) for c in candidates):
                missing.append(f"{path}: {name}")
    assert not missing, "documents named but not in the repository:\n" + "\n".join(missing)


def heading_anchors(text):
    """The anchors GitHub gives a Markdown file's headings: lower case, every character but letters,
    digits, spaces, '-' and '_' dropped, spaces made '-'; headings in fenced code are none."""
    out, fence = set(), False
    for line in text.splitlines():
        if line.strip().startswith(("```", "~~~")):
            fence = not fence
        elif not fence and re.match(r"#{1,6} ", line):
            title = line.lstrip("#").strip().lower()
            out.add("".join(c for c in title if c.isalnum() or c in " -_").replace(" ", "-"))
    return out


def test_heading_anchors_as_github_makes_them():
    assert heading_anchors("## 3. The retrospective term, the kink and `--kink-grad`\n```\n# no\n```\n### α × 2") == {
        "3-the-retrospective-term-the-kink-and---kink-grad", "α--2"}


def test_every_link_to_a_section_finds_it():
    """A link to FILE#anchor (or #anchor on its own page) names a heading of that file: a section
    moved to an appendix page leaves no link behind to where it was."""
    broken = []
    for path in (f for f in repo_files() if f.endswith(".md")):
        text = read(path)
        for target in MD_LINK.findall(text):
            if re.match(r"[a-z]+:", target) or "#" not in target:
                continue
            base, anchor = target.split("#", 1)
            file = os.path.normpath(os.path.join(os.path.dirname(path), base)) if base else path
            if os.path.isfile(os.path.join(ROOT, file)) and anchor not in heading_anchors(read(file)):
                broken.append(f"{path}: {target}")
    assert not broken, broken


def test_no_file_points_outside_the_repository():
    found = [f"{path}: {name}" for path in repo_files() if (text := read(path)) is not None
             for name in OUTSIDE if name in text]
    assert not found, found


def test_the_checks_find_what_they_look_for():
    """The two scans on a page and a script written out by hand."""
    page = ("See [the design](design.md#3-the-retrospective-term), [gone](nowhere.md), "
            "[a site](https://example.org/x.md), [this page](#top) and docs/results.md; "
            "https://github.com/o/r/blob/main/README.md is a URL; `plot.py --out new.md > log.md`, $D/x.md.\n")
    assert named_documents("docs/page.md", page) == [
        ("design.md#3-the-retrospective-term", ["docs/design.md"]), ("nowhere.md", ["docs/nowhere.md"]),
        ("docs/results.md", ["docs/results.md", "docs/docs/results.md"])]
    script = '"""Docstring naming docs/speed.md."""\nx = "docs/made_up.md"  # a comment naming old.md\n'
    assert {n for n, _ in named_documents("scripts/s.py", script)} == {"docs/speed.md", "docs/made_up.md", "old.md"}
    assert {n for n, _ in named_documents("tests/t.py", script)} == {"docs/speed.md", "old.md"}  # a test's data is no reference


# ---------------------------------------------------------------------------------------------
# LICENSE and CITATION.cff
# ---------------------------------------------------------------------------------------------
PAPER = "SARC: Soft Actor Retrospective Critic"
PAPER_AUTHORS = ["Verma", "Chopra", "Subramanian", "Sarkar", "Puri", "Gupta", "Krishnamurthy"]
DATA_REPOSITORY = "https://github.com/sukritiverma1996/SARC"
# CFF 1.2.0: the keys a file and a reference must have, and the reference types used here
REQUIRED, REFERENCE_REQUIRED = {"cff-version", "message", "title", "authors"}, {"type", "title", "authors"}


def test_license_is_mit():
    text = open(os.path.join(ROOT, "LICENSE")).read()
    assert text.startswith("MIT License\n") and "Copyright (c) 2026 the SARC reproduction contributors" in text
    assert "THE SOFTWARE IS PROVIDED \"AS IS\", WITHOUT WARRANTY OF ANY KIND" in text


def test_citation_cff_has_the_required_keys_and_cites_the_paper():
    text = open(os.path.join(ROOT, "CITATION.cff")).read()
    top = {line.split(":", 1)[0] for line in text.splitlines() if re.match(r"[a-z][\w-]*:", line)}
    assert REQUIRED <= top and "cff-version: 1.2.0" in text.splitlines()  # without a YAML parser
    yaml = pytest.importorskip("yaml")
    cff = yaml.safe_load(text)
    assert REQUIRED <= set(cff) and cff["cff-version"] == "1.2.0" and cff["type"] == "software"
    assert cff["license"] == "MIT" and all("name" in a or "family-names" in a for a in cff["authors"])
    for ref in cff["references"]:
        assert REFERENCE_REQUIRED <= set(ref) and ref["type"] in {"article", "data", "software"}
        assert [a["family-names"] for a in ref["authors"]] == PAPER_AUTHORS
    paper, data = cff["references"]
    assert paper["title"] == PAPER and paper["type"] == "article" and isinstance(paper["year"], int)
    assert data["type"] == "data" and data["repository"] == DATA_REPOSITORY
