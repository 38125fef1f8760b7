"""``python -m nsjax.reproduce --merge``: reports of one experiment's seeds, trained apart, joined
into one (``nsjax.reproduction.merge``), on the committed report's UR5 rows split by hand."""

import json

import numpy as np
import pytest

from nsjax.analysis import stats
from nsjax.cli import reproduce
from nsjax.reproduction import docblocks, merge, report


def _part(rep: dict, base: int, value_of: dict) -> dict:
    """A one-seed report of seed 0 of base seed ``base``: the committed UR5 rows, each figure's
    value ``value_of[figure]``, trained by ``--seeds 1 --seed base``."""
    rows = []
    for r in rep["rows"]:
        if r["table"] != "ur5":
            continue
        cmd = r["command"].replace("--seeds 5 --seed 0", f"--seeds 1 --seed {base}")
        cmd = cmd.replace("/ur5-ae-p8", f"/s{base}/ur5-ae-p8")
        rows.append(
            dict(
                r,
                per_seed=[value_of[r["figure"]]],
                seeds=[0],
                base_seed=base,
                runs=1,
                wall_s=100.0 + base,
                command=cmd,
                run_dir=f"/runs/s{base}/ur5-ae-p8",
                figures=[f"/runs/s{base}/ur5-ae-p8/learning_curves.png"],
            )
        )
    return dict(rep, rows=rows, tables=["ur5"], command=f"reproduce --seed {base}")


@pytest.fixture(scope="module")
def parts():
    rep = json.loads(docblocks.REPORT.read_text())
    figs = [r["figure"] for r in rep["rows"] if r["table"] == "ur5"]
    values = [[2.0, 3.0], [4.0, 3.0], [1.0, 2.0]]  # per base seed: one value per figure
    return figs, [
        (f"r{b}.json", _part(rep, b, dict(zip(figs, v, strict=True)))) for b, v in enumerate(values)
    ]


def test_the_seeds_of_three_reports_make_one_row_per_figure(parts):
    figs, reps = parts
    merged = merge.merge_reports(reps, "merge-cmd")
    assert [r["figure"] for r in merged["rows"]] == figs
    snap = merged["rows"][0]
    assert snap["per_seed"] == [2.0, 4.0, 1.0] and snap["runs"] == 3
    ci = stats.mean_ci([2.0, 4.0, 1.0])  # the interval over all three seeds, anew
    assert snap["mean"] == pytest.approx(7 / 3) and snap["ci_low"] == pytest.approx(ci.low)
    assert snap["ci_high"] == pytest.approx(ci.high) and snap["base_seed"] is None
    assert [p["base_seed"] for p in snap["parts"]] == [0, 1, 2]
    assert snap["wall_s"] == pytest.approx(303.0)
    assert merged["rows"][1]["per_seed"] == [3.0, 3.0, 2.0]
    assert report._seeds(snap) == "0 (0), 0 (1), 0 (2)"
    # a merge of a merge and a third report: the same rows as all three at once
    again = merge.merge_reports([("m.json", merge.merge_reports(reps[:2])), reps[2]])
    assert [r["per_seed"] for r in again["rows"]] == [r["per_seed"] for r in merged["rows"]]
    assert np.isclose(again["rows"][0]["mean"], snap["mean"])


def test_the_merged_report_names_each_part_s_command(parts, tmp_path):
    _, reps = parts
    merged = merge.merge_reports(reps, "merge-cmd")
    md = report.write_report(merged, tmp_path / "M.md").with_suffix(".md").read_text()
    assert "Merged from 3 reports" in md and "`reproduce --seed 2`" in md
    for b in range(3):
        assert f"--seeds 1 --seed {b} --out /work/runs/suite/s{b}/ur5-ae-p8" in md
    assert "| 2.00, 4.00, 1.00 | 0 (0), 0 (1), 0 (2) | 3 |" in md
    for b in range(3):  # each run's own line: its eval.json, its figures once
        assert (
            f"- `ur5-ae-p8`: `/runs/s{b}/ur5-ae-p8/eval.json`; figures: learning_curves.png;" in md
        )


def test_a_seed_twice_other_flags_or_a_missing_figure_are_refused(parts):
    _, reps = parts
    with pytest.raises(merge.MergeError, match="seed 0 of base seed 1 is in r1.json and r1b"):
        merge.merge_reports([reps[0], reps[1], ("r1b.json", reps[1][1])])
    with pytest.raises(merge.MergeError, match="seed 0 of base seed 1 is in r1.json and r1.json"):
        merge.merge_reports([("m.json", merge.merge_reports(reps[:2])), reps[1]])  # again
    other = json.loads(json.dumps(reps[1][1]))
    for r in other["rows"]:
        r["command"] += " --iterations 10"
    with pytest.raises(merge.MergeError, match="other flags"):
        merge.merge_reports([reps[0], ("o.json", other)])
    short = dict(reps[1][1], rows=reps[1][1]["rows"][:1])
    with pytest.raises(merge.MergeError, match="s.json has no row"):
        merge.merge_reports([reps[0], ("s.json", short)])
    with pytest.raises(merge.MergeError, match="two reports or more"):
        merge.merge_reports(reps[:1])


def test_the_cli_writes_the_merged_report_or_says_in_one_line_what_is_wrong(
    parts, tmp_path, capsys
):
    _, reps = parts
    files = []
    for name, rep in reps[:2]:
        (tmp_path / name).write_text(json.dumps(rep))
        files.append(str(tmp_path / name))
    out = tmp_path / "merged" / "M.md"
    assert reproduce.main(["--merge", *files, "--report", str(out)]) == 0
    got = json.loads(out.with_suffix(".json").read_text())
    assert got["rows"][0]["per_seed"] == [2.0, 4.0] and "--merge" in got["command"]
    capsys.readouterr()
    (tmp_path / "bad.json").write_text("{not json")
    (tmp_path / "list.json").write_text("[1, 2]")
    cases = [
        ([*files, str(tmp_path / "none.json")], str(out), "no such report"),
        ([*files, str(tmp_path / "bad.json")], str(out), "is not a report's JSON"),
        ([*files, str(tmp_path / "list.json")], str(out), "is not a report's JSON"),
        (files, files[0], "is one of the reports merged"),
        (files, "", "give its path with --report"),
    ]
    before = out.with_suffix(".json").read_text()
    for inputs, dest, what in cases:
        argv = ["--merge", *inputs] + (["--report", dest] if dest else [])
        assert reproduce.main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and what in err and err.startswith("error: ")
    assert out.with_suffix(".json").read_text() == before  # nothing overwritten
    assert json.loads((tmp_path / reps[0][0]).read_text()) == reps[0][1]
