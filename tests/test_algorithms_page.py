"""docs/algorithms.md's list of logged columns is what the scripts log: each script, with the
flags that add columns, run as a user would on a tiny Pendulum run, and its progress.csv header
and TensorBoard tags compared with the page's table."""
import csv
import os
import re
from pathlib import Path

import pytest

from helpers import ROOT, TINY, run_dir, run_script, tensorboard_scalars

PAGE = Path(ROOT) / "docs" / "algorithms.md"
SCRIPTS = ("sac", "sarc", "td3", "ddpg")
# each flag that adds columns once; one 200-step epoch (gradient steps from step 100 on)
RUNS = [("sac", []), ("sac", ["--autotune", "--q-push", "2"]), ("sarc", []), ("sarc", ["--q-push", "1"]),
        ("td3", []), ("ddpg", [])]


def page_columns():
    """{column: (rule, tag)} from the page's table; rule(script, flags) says whether it is logged."""
    out = {}
    for line in PAGE.read_text().splitlines():
        m = re.match(r"^\| `(\w+)` \| ([^|]+) \| ([^|]+) \|", line)
        if not m:
            continue
        rules = []
        for part in m.group(2).split(";"):
            who, _, flag = part.strip().partition(" with ")
            scripts = set(SCRIPTS) if who == "all" else {s.strip() for s in who.split(",")}
            rules.append((scripts, flag.strip("` ") or None))
        out[m.group(1)] = (lambda script, flags, rules=rules: any(script in s and (f is None or f in flags)
                                                                   for s, f in rules), m.group(3).strip())
    return out


@pytest.mark.parametrize("script,flags", RUNS, ids=[" ".join([s, *f]) for s, f in RUNS])
def test_page_lists_exactly_the_columns_a_run_logs(tmp_path, script, flags):
    run_script(f"{script}.py", tmp_path, *TINY, "--env", "Pendulum-v1", "--total-steps", "200", *flags)
    path = run_dir(tmp_path, "Pendulum-v1", script)
    with open(os.path.join(path, "progress.csv"), newline="") as f:
        header = next(csv.reader(f))
    listed = page_columns()
    assert len(listed) >= 20
    assert set(header) == {c for c, (logged, _) in listed.items() if logged(script, flags)}
    tags = set(tensorboard_scalars(path))
    for col in header:
        tag = listed[col][1]
        if tag in ("eval/", "losses/") or col == "SPS":
            assert f"{tag}{col}" in tags, col
    assert {"charts/episodic_return", "charts/episodic_length"} <= tags
