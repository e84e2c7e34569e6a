"""Tests of the pages in docs/: each leads with its answer, and none speaks of sessions (issue 33)."""
import re
from pathlib import Path

import pytest

from helpers import ROOT as _ROOT

ROOT = Path(_ROOT)

PAGES = sorted((Path(ROOT) / "docs").glob("*.md"))
MAX_WORDS_BEFORE_RESULTS = 300
SESSIONS = re.compile(r"\b(this|last|previous|next)\s+session\b", re.I)


def words_before_first_result(text):
    """The prose words a reader meets before the page's first table or figure, and whether it has one.

    The first table or figure is the first line that is a Markdown table row (`|...`), an image
    (`![`), or a `<!-- table: FILE -->` marker (a table a script generates and the page includes,
    whatever its form inside: a Markdown table or an indented or fenced block). Prose is every
    other line before it but the title (the first `# ` line): headings, paragraphs, list items and
    bold captions count; blank lines, HTML comments (over lines or within one), fenced blocks (```
    or ~~~) and indented code blocks (lines indented four spaces or more that follow a blank line
    or another such line: the commands a page shows) do not. A word is a whitespace-separated token with a letter or digit
    in it, so `±` or `—` alone is none. A page with neither a table nor a figure (a design note)
    has no result to lead with and returns (count of all its prose words, False).
    """
    words, title_seen = 0, False
    for kind, stripped in page_lines(text):
        if kind == "result":
            return words, True
        if kind == "prose":
            if not title_seen and stripped.startswith("# "):
                title_seen = True
                continue
            words += count_words(stripped)
    return words, False


def count_words(line):
    return sum(1 for w in line.split() if re.search(r"\w", w))


def page_lines(text):
    """(kind, line) for each line a reader meets, as words_before_first_result describes: kind
    "result" for a table row, an image or a `<!-- table:` marker; "prose" for the rest, its
    in-line comments taken out; blank lines, comments, fenced and indented code are left out."""
    fence, comment, code, previous_blank = None, False, False, True
    for line in text.splitlines():
        stripped = line.strip()
        if comment:  # inside a multi-line HTML comment
            comment = "-->" not in stripped
            continue
        if fence:
            fence = None if stripped.startswith(fence) else fence
            continue
        if stripped.startswith(("```", "~~~")):
            fence = stripped[:3]
            continue
        if stripped.startswith(("<!-- table:", "|", "![")):
            yield "result", stripped
            continue
        blank = not stripped
        code = (line.startswith("    ") or line.startswith("\t")) and not blank and (previous_blank or code)
        previous_blank = blank
        if blank or code:
            continue
        # a comment within the line has no words; one that goes on over the next lines, none there
        stripped, opened, _ = re.sub(r"<!--.*?-->", "", stripped).partition("<!--")
        comment = bool(opened)
        yield "prose", stripped


def test_words_before_first_result_counts_as_its_docstring_says():
    """A page written out by hand, its prose counted by hand: 2 + 4 + 3 + 2 + 4 = 15 words."""
    page = "\n".join([
        "# A title of six words here",          # the title: not counted
        "",
        "## Two words",                          # 2
        "",
        "- one two three four — ±",              # 4 (the bullet, the dash and ± are no words)
        "<!-- a comment of many words here",     # a comment over two lines: not counted
        "   still the comment -->",
        "",
        "    python scripts/plot.py --out x.png  # an indented command: not counted",
        "    python scripts/table.py",
        "",
        "```",
        "fenced words are not prose",
        "```",
        "Three words here. <!-- a note -->",     # 3 (a comment within a line: no words)
        "    continued, indented",               # 2: indented, but a paragraph's continuation (no blank line above)
        "",
        "Four words, then table.",               # 4
        "<!-- table: docs/x/y.md -->",
        "**the caption** of the table",
        "| a | b |",
    ])
    assert words_before_first_result(page) == (2 + 4 + 3 + 2 + 4, True)
    assert words_before_first_result("# T\n\nfive words and no table") == (5, False)
    assert words_before_first_result("# T\n\nthree short words\n\n![a figure](f.png)\n\nmore words after") == (3, True)
    assert words_before_first_result("# T\n\none two\n| a | b |\n") == (2, True)


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_page_leads_with_its_results(page):
    """At most 300 prose words before a result page's first table or figure (issue 33: the answer
    in a few bullets, then its table and figure; the setup, limits and investigations after)."""
    words, has_result = words_before_first_result(page.read_text())
    if has_result:
        assert words <= MAX_WORDS_BEFORE_RESULTS, f"docs/{page.name}: {words} words before its first table or figure"


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_page_does_not_speak_of_sessions(page):
    """A page states facts (with dates or machines where they matter), not who did what when."""
    found = [m.group(0) for m in SESSIONS.finditer(page.read_text())]
    assert not found, f"docs/{page.name} says {found}"


NUMBER = re.compile(r"(?<![\w.])[−+-]?\d+(?:\.\d+)?(?![\w.]*\d)")


def numbers(text):
    """The numbers of a text as (value, decimals): '−15.2' is (-15.2, 1); 100k, x2 and ids are left out."""
    out = []
    for m in NUMBER.finditer(text):
        tok = m.group(0).replace("−", "-").lstrip("+")
        end = text[m.end():m.end() + 1]
        if end and (end.isalpha() and end not in "×"):  # 100k, 2M, 3rd: a size or a name, not a figure
            continue
        out.append((float(tok), len(tok.split(".")[1]) if "." in tok else 0))
    return out


def test_numbers_reads_figures_as_a_reader_does():
    assert numbers("P 0.41 [0.27, 0.55], −15.2 (p = 0.80) at 100k, 2M steps, 1 of 46, 2.7×") == [
        (0.41, 2), (0.27, 2), (0.55, 2), (-15.2, 1), (0.80, 2), (1, 0), (46, 0), (2.7, 1)]


def in_order(want, block):
    """Whether the numbers want appear in block in that order (others between them allowed), each
    rounded from one given with at least as many decimals."""
    i = 0
    for w, dw in want:
        while i < len(block) and not (block[i][1] >= dw and round(block[i][0], dw) == w):
            i += 1
        if i == len(block):
            return False
        i += 1
    return True


def test_readme_results_table_numbers_are_on_the_linked_pages():
    """The figures in the answer column of each row of the README's results table are all in one
    paragraph (or table) of the page the row links to, in the same order, each at the README's
    precision or finer (456 is 456.0 there): a number changed in one place only fails here."""
    readme = (ROOT / "README.md").read_text()
    table = readme.split("## What has been found")[1].split("\n\n", 2)[2].split("\n\n")[0]
    rows = [line for line in table.splitlines() if line.startswith("|") and not line.startswith("|---")][1:]
    assert len(rows) >= 9
    missing = []
    for row in rows:
        cells = [c.strip() for c in row.strip("|").split("|")]
        answer, link = cells[-2], re.search(r"\]\(([^)#]+)", cells[-1]).group(1)
        blocks = [numbers(b) for b in re.split(r"\n\s*\n", (ROOT / link).read_text())]
        want = numbers(answer)
        if not any(in_order(want, block) for block in blocks):
            missing.append(f"{cells[0]}: {want} are not together on {link}")
    assert not missing, missing


ISSUE = re.compile(r"\bissues?\s+\d+", re.I)  # this project's; another project's is "pytorch/pytorch issue #7172"


@pytest.mark.parametrize("page", [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))], ids=lambda p: p.name)
def test_page_names_no_issue_number(page):
    """Issues are not a reader's document: a page says what was found, not which issue asked."""
    assert not ISSUE.findall(page.read_text()), page


MAX_PROSE_WORDS = 3000  # a results page; its investigations go to docs/appendix/, linked from it


def prose_words(text):
    """Prose words of a whole page, its title included, outside its tables, figures, code and
    comments (the lines page_lines calls prose)."""
    return sum(count_words(line) for kind, line in page_lines(text) if kind == "prose")


def test_prose_words_counts_as_its_docstring_says():
    page = "# Title two\n\nOne two three.\n\n| a | b |\n|---|---|\n\n    code here\n\n```\nfenced\n```\n<!-- x y -->\n- four five"
    assert prose_words(page) == 2 + 3 + 2


@pytest.mark.parametrize("page", [p for p in PAGES if p.name != "design.md"], ids=lambda p: p.name)
def test_results_page_is_at_most_3000_prose_words(page):
    """docs/design.md is a reference and may be longer; every other page reads in a few minutes."""
    assert prose_words(page.read_text()) <= MAX_PROSE_WORDS


def test_readme_is_at_most_200_lines():
    """The README is a first screen and an index: what SARC is, two commands, what was found, where."""
    assert len((ROOT / "README.md").read_text().splitlines()) <= 200


def readme_first_screen_order(text):
    """Where the README's first screen says, in turn: what SARC is (the retrospective term and what
    it is for), the two commands, the headline finding, the kink paragraph; the first occurrence of
    each, in characters from the start (-1: absent)."""
    marks = [r"the \*retrospective\* term .*?\|Q − Q_prev\|", r"    pip install -r requirements\.txt\n    python sarc\.py ",
             r"\*\*What we found\*\*", r"\*\*The kink\.\*\*"]
    return [m.start() if (m := re.search(p, text, flags=re.S)) else -1 for p in marks]


def test_readme_first_screen_says_what_sarc_is_then_two_commands_then_the_finding_then_the_kink():
    text = (ROOT / "README.md").read_text()
    where = readme_first_screen_order(text)
    assert -1 not in where and where == sorted(where), where
    assert where[-1] < len("\n".join(text.splitlines()[:40]))  # all on the first 40 lines
    purpose = text[where[0]:where[1]]
    assert "pulls the critic" in purpose and "converge faster" in purpose  # what the term is for
    swapped = text.replace("**What we found**", "@@").replace("**The kink.**", "**What we found**").replace("@@", "**The kink.**")
    assert readme_first_screen_order(swapped) != sorted(readme_first_screen_order(swapped))  # the check can fail


RESULTS_PAGES = ["autotune6.md", "claims.md", "long_horizon.md", "pybullet.md", "reproduction.md", "results.md"]


@pytest.mark.parametrize("page", RESULTS_PAGES)
def test_results_page_links_the_methods_page(page):
    """The tests are explained once, in docs/methods.md, and each results page points there."""
    assert "](methods.md)" in (ROOT / "docs" / page).read_text()


def test_readme_says_how_to_install_the_cpu_build_of_torch():
    """A plain pip install of torch on a machine without a local CPU wheel fetches a CUDA build."""
    readme = (ROOT / "README.md").read_text()
    assert "pip install torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu" in readme
    pinned = re.search(r"^torch==(\S+)", (ROOT / "requirements.txt").read_text(), flags=re.M).group(1)
    assert f"torch=={pinned} --index-url" in readme  # the same version as requirements.txt pins


def test_readme_cost_table_is_the_measured_speeds_hours():
    """The README's CPU-hours of the paper's presets and the speeds it quotes are what
    scripts/analysis/costs.py computes from the kept 100k runs' own time columns."""
    import sys
    sys.path.insert(0, str(ROOT / "scripts" / "analysis"))
    import costs
    sps = costs.speeds([str(ROOT / "results" / d) for d in ("table1_100k", "fingerspin_legacy", "pybullet_100k")])
    hours = costs.preset_hours(sps)
    readme = (ROOT / "README.md").read_text()
    for name, h in hours.items():
        row = re.search(rf"^\| `{name}` \|.*\| ([\d,]+) \|$", readme, flags=re.M)
        assert row and row.group(1) == f"{h:,.0f}", (name, row and row.group(1), h)
    total = re.search(r"^\| all six \|.*\| ([\d,]+) \|$", readme, flags=re.M).group(1)
    assert total == f"{sum(hours.values()):,.0f}"
    quoted = re.search(r"DMC: SARC (\d+), SAC (\d+), TD3 (\d+), DDPG (\d+) steps/s; PyBullet: SARC (\d+), SAC (\d+)", readme)
    want = [sps[(a, "DMC")][0] for a in ("sarc", "sac", "td3", "ddpg")] + [sps[(a, "PyBullet")][0] for a in ("sarc", "sac")]
    assert [int(x) for x in quoted.groups()] == [round(w) for w in want]


LINK = re.compile(r"\[([^\]]+)\]\(([^)\s]+)\)")


@pytest.mark.parametrize("page", [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))],
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_every_link_label_names_the_page_and_section_it_goes_to(page):
    """A link whose label names a page (a docs/ path) or a section ("section N", "§N") goes to
    that page and that section (that the file and anchor exist: tests/test_repo.py)."""
    bad = []
    for label, target in LINK.findall(page.read_text()):
        if re.match(r"^[a-z]+:", target):  # http:, https:, mailto:
            continue
        file, _, anchor = target.partition("#")
        dest = (page.parent / file).resolve() if file else page
        named = re.search(r"(docs/[\w/.-]+\.md)", label)
        if named and (ROOT / named.group(1)).resolve() != dest:
            bad.append(f"{label} -> {target}: the label names another page")
        section = re.search(r"(?:section|§)\s*(\d+)", label)
        if section and anchor and not anchor.startswith(section.group(1)):
            bad.append(f"{label} -> {target}: the label names another section")
    assert not bad, bad


MAX_RESULTS_WORDS = 10_000


def test_readme_and_results_pages_read_in_their_word_budget():
    """The README and the results pages together hold at most 10,000 prose words; what is cut
    from them goes to docs/appendix/, linked where it is summarised (docs/design.md,
    docs/methods.md, docs/algorithms.md and docs/speed.md are references, not counted)."""
    pages = [ROOT / "README.md", *(ROOT / "docs" / p for p in RESULTS_PAGES)]
    total = sum(prose_words(p.read_text()) for p in pages)
    assert total <= MAX_RESULTS_WORDS, total


FAMILY_WORDS = {"TD3": "td3", "DDPG": "ddpg", "delayed SAC": "sac_delayed", "SARC": "sarc", "SAC": "sac"}


def figure_captions():
    """(page, png, caption, plot.py command) for each plot.py figure of docs/ shown with a caption
    (an italic paragraph within the lines after it) and the command that draws it."""
    import shlex
    out = []
    for page in sorted((ROOT / "docs").rglob("*.md")):
        text = page.read_text()
        for m in re.finditer(r"!\[[^\]]*\]\(((?:\.\./)?[\w/.-]+\.png)\)", text):
            png = "docs/" + m.group(1).removeprefix("../")
            cmd = next((line.strip().strip("`") for line in text.splitlines()
                        if "python scripts/plot.py" in line and re.search(rf"--out {re.escape(png)}\b", line)), None)
            after = text[m.end():m.end() + 1500].split("\n\n")
            caption = next((p for p in after[1:4] if p.strip().startswith("*")), None)
            if cmd and caption:
                out.append((page.name, png, " ".join(caption.split()), shlex.split(cmd[cmd.index("python"):])))
    return out


def test_each_caption_names_only_series_its_figure_draws():
    """A plot.py figure's caption speaks of the authors' (dashed) curves only where its command
    draws them (--reference), and of an algorithm only where the command draws one of its runs."""
    found = figure_captions()
    assert len(found) >= 8
    bad = []
    for page, png, caption, words in found:
        algos = words[words.index("--algos") + 1:] if "--algos" in words else None
        if algos is not None:
            algos = algos[:next((i for i, w in enumerate(algos) if w.startswith("--")), len(algos))]
        if re.search(r"authors'|dashed", caption) and "--reference" not in words:
            bad.append(f"{page} {png}: the caption names the authors' curves, the command draws none")
        text = caption
        for label, fam in FAMILY_WORDS.items():  # longest first: "delayed SAC" before "SAC"
            if re.search(rf"\b{re.escape(label)}\b", text) and algos is not None:
                if not any(a == fam or a.startswith(fam + "_") for a in algos):
                    bad.append(f"{page} {png}: the caption names {label}, the command draws {algos}")
            text = re.sub(rf"\b{re.escape(label)}\b", "", text)
    assert not bad, bad
