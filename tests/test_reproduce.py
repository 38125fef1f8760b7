"""``python -m nsjax.reproduce`` end to end on the tests' sizes (``--tiny``): the report's rows
against the run directories, reuse, resume of a cut run, a damaged run redone, bad input; and
``nsjax.analysis.stats.mean_ci``.

The suite runs two Open Maze experiments of two tables: Table 14's LSTM-AE + fitness row and
Table 13's archive + fitness row, at the sizes of ``tiny_run`` and ``tiny_ae_run``: the same
programs, which the session's compilation cache then loads instead of compiling again.
"""

import json
import shutil

import numpy as np
import pytest

from nsjax.analysis import evaluation, stats
from nsjax.cli import docblocks as docblocks_cli
from nsjax.cli import reproduce
from nsjax.config import RunConfig
from nsjax.driver import rundir
from nsjax.reproduction import docblocks, experiments, jobs, report, schedule
from nsjax.reproduction import suite as suite_lib

ONLY = ["open-lstm-fit", "open-ae-fit-p10"]
#: Tables 13-15's three counts, a row each (experiments.UNIQUE_COUNTS)
KEYS = ["unique_consecutive", "unique_vs_later", "unique_vs_all"]
THESIS = {"open-lstm-fit": 5.4, "open-ae-fit-p10": 9.6}


def _suite(out, report, *extra) -> int:
    argv = ["--tiny", "--only", *ONLY, "--procs", "1", "--out", str(out), "--report", str(report)]
    return reproduce.main(argv + list(extra))


def _read(report):
    return json.loads(report.with_suffix(".json").read_text())


@pytest.fixture(scope="module")
def suite(tmp_path_factory):
    """The suite run once: (out, report path, the report's JSON)."""
    d = tmp_path_factory.mktemp("reproduce")
    out, report = d / "runs", d / "REPRODUCTION.md"
    assert _suite(out, report) == 0
    return out, report, _read(report)


def _copy(suite, tmp_path):
    out = tmp_path / "runs"
    shutil.copytree(suite[0], out)
    return out, tmp_path / "R.md"


def test_report_rows_match_the_run_directories(suite):
    out, report, rep = suite
    assert rep["profile"] == "tiny" and rep["runs_trained"] == 2 and rep["runs_failed"] == []
    assert len(rep["commit"]["commit"]) == 40 and rep["machine"]["cores_available"] >= 1
    exps = {e.name: e for e in experiments.EXPERIMENTS}
    # the three counts of each, side by side
    assert [r["experiment"] for r in rep["rows"]] == [n for n in ONLY for _ in KEYS]
    assert [r["metric"] for r in rep["rows"]] == [f"per_seed[].{k}" for k in KEYS] * 2
    for row in rep["rows"]:
        run = rundir.load(row["run_dir"])
        cfg, summary = run.config, run.summary
        assert (row["runs"], row["seeds"], row["base_seed"]) == (2, [0, 1], 0)
        assert cfg.seeds == 2 and cfg.iterations == 4 and cfg.env == "open-maze"
        assert cfg.policies == (2 if row["experiment"] == "open-ae-fit-p10" else 1)
        assert row["wall_s"] == pytest.approx(summary["compile_seconds"] + summary["run_seconds"])
        # the figure recomputed from eval.py's own evaluation of the run directory
        result = evaluation.evaluate(run, exps[row["experiment"]].threshold)
        key = row["metric"].removeprefix("per_seed[].")
        values = [float(r[key]) for r in result["per_seed"]]
        assert row["per_seed"] == values
        assert row["mean"] == pytest.approx(np.mean(values))
        assert row["ci_low"] <= row["mean"] <= row["ci_high"]
        assert row["thesis"] == THESIS[row["experiment"]]
        assert row["figure"].startswith(
            {
                "open-lstm-fit": "unique trajectories of 2 snapshots",
                "open-ae-fit-p10": "unique final trajectories of 2 policies",
            }[row["experiment"]]
        )
        written = json.loads((run.path / "eval.json").read_text())
        assert [r[key] for r in written["per_seed"]] == values
        assert row["figures"] and all(
            f.startswith(str(run.path)) and (run.path / f.split("/")[-1]).is_file()
            for f in row["figures"]
        )
    md = report.read_text()
    assert (
        "Profile `tiny`" in md
        and "Table 14" in md
        and "Tables 13, 15" in md
        and rep["commit"]["commit"][:12] in md
    )
    # the suite ran one experiment of each table: the report names the others as missing
    missing = md.split("Experiments of these tables not in this report: ")[1].split("\n")[0]
    assert "`open-none-fit`" in missing and "`open-both-fit-p10`" in missing
    assert not any(f"`{name}`" in missing for name in ONLY)
    for row in rep["rows"]:
        assert row["run_dir"] in md and row["command"] in md
    assert md.count("trained at this report's commit") == len(ONLY)  # each run's provenance


def test_a_second_invocation_trains_nothing(suite, tmp_path, monkeypatch):
    out, report = _copy(suite, tmp_path)

    def no_training(argv):
        raise AssertionError(f"train.py {' '.join(argv)}: trained again")

    monkeypatch.setattr(reproduce, "_train_here", no_training)
    assert _suite(out, report, "--no-plots") == 0
    rep = _read(report)
    assert rep["runs_trained"] == 0 and rep["runs_reused"] == 2
    assert [r["per_seed"] for r in rep["rows"]] == [r["per_seed"] for r in suite[2]["rows"]]


def test_a_damaged_run_is_redone_and_a_cut_one_resumed(suite, tmp_path, capsys, monkeypatch):
    out, report = _copy(suite, tmp_path)
    (out / "open-lstm-fit" / "summary.json").write_text('{"seeds": [')  # unreadable
    (out / "open-ae-fit-p10" / "summary.json").unlink()  # killed before its summary
    started, train_here = [], reproduce._train_here
    monkeypatch.setattr(reproduce, "_train_here", lambda a: started.append(a) or train_here(a))
    assert _suite(out, report, "--no-plots", "--watchdog", "900") == 0
    # --watchdog reaches the run trained again and the resumed one (train.py --resume takes it)
    assert sorted(a[0] for a in started) == ["--env", "--resume"]
    assert all(a[-2:] == ["--watchdog", "900"] for a in started)
    assert reproduce.main(["--only", "open-lstm-fit", "--watchdog", "-1", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--watchdog -1: give seconds, or 0 to turn it off" in err
    assert "open-lstm-fit" in err and "is damaged" in err and "open-lstm-fit.old0" in err
    assert "open-ae-fit-p10 was cut short" in err and "resuming it" in err
    assert (out / "open-lstm-fit.old0" / "summary.json").read_text() == '{"seeds": ['  # kept
    rep = _read(report)
    assert rep["runs_trained"] == 2
    # redone and resumed, the figures are those of the first suite (training is deterministic)
    assert [r["per_seed"] for r in rep["rows"]] == [r["per_seed"] for r in suite[2]["rows"]]
    for name in ONLY:
        rundir.load(out / name)


def test_another_config_in_the_directory_is_moved_aside(suite, tmp_path):
    out, report = _copy(suite, tmp_path)
    cfg_file = out / "open-lstm-fit" / "config.json"
    cfg = json.loads(cfg_file.read_text())
    cfg["iterations"] = 3
    cfg_file.write_text(json.dumps(cfg))
    exp = next(e for e in experiments.EXPERIMENTS if e.name == "open-lstm-fit")
    flags = experiments.train_flags(exp, "tiny", None, 0)
    job = jobs.Job(exp, out / exp.name, flags, reproduce.expected_config(flags, out / exp.name))
    assert jobs.inspect(job)[0] == "stale"
    assert "iterations 3 (expected 4)" in jobs.inspect(job)[1]
    jobs.settle(job, lambda line: None)  # moved aside (kept), to be trained again
    assert job.state == "new" and not job.path.exists()
    assert json.loads((out / "open-lstm-fit.old0" / "config.json").read_text())["iterations"] == 3


def test_a_run_made_in_another_checkout_is_reused(suite, tmp_path):
    """Where a run was made (its ``out``, the ``env_path`` a ``gym:`` run records: the checkout
    it started in) is not what it is: a finished run is reused from another checkout."""
    out, report = _copy(suite, tmp_path)
    cfg_file = out / "open-lstm-fit" / "config.json"
    cfg = json.loads(cfg_file.read_text())
    cfg_file.write_text(json.dumps(dict(cfg, env_path=["/another/checkout"])))
    exp = next(e for e in experiments.EXPERIMENTS if e.name == "open-lstm-fit")
    flags = experiments.train_flags(exp, "tiny", None, 0)
    job = jobs.Job(exp, out / exp.name, flags, reproduce.expected_config(flags, out / exp.name))
    assert jobs.inspect(job)[0] == "done"


def test_a_report_block_is_filled_from_the_reports_json():
    """``nsjax.cli.docblocks``: a marked block takes its table's rows of the JSON (the old text
    goes), a table the report lacks says so, the text around the blocks stays."""
    rep = json.loads(docblocks.REPORT.read_text())  # the committed report, less its ur5 rows
    rep = dict(rep, rows=[r for r in rep["rows"] if r["table"] != "ur5"])
    rep["tables"] = [t for t in rep["tables"] if t != "ur5"]
    table = rep["rows"][0]["table"]
    text = f"intro\n<!-- report:{table} -->\nold 9.9\n<!-- /report -->\nhand: 3.2\n"
    text += "<!-- report:ur5 -->\n<!-- /report -->\n"
    new = docblocks.fill(text, rep)
    body = lambda t, table: t.split(f"<!-- report:{table} -->")[1].split("<!-- /report -->")[0]
    got = body(new, table)
    rows = [r for r in rep["rows"] if r["table"] == table]
    assert "old 9.9" not in got and f"profile **{rep['profile']}**" in got
    for row in rows:
        assert row["figure"] in got and row["title"] in got
        assert f"**{report._fmt(row['mean'])}** [{report._fmt(row['ci_low'])}," in got
    others = {r["title"] for r in rep["rows"]} - {r["title"] for r in rows}
    assert rep["commit"]["commit"][:12] in got and not any(f"| {t} |" in got for t in others)
    assert "Not in the report yet" in body(new, "ur5")
    assert new.startswith("intro\n") and "\nhand: 3.2\n" in new
    assert docblocks.fill(new, rep) == new
    changed = dict(rep, rows=[dict(rows[0], mean=1.25)])
    assert "**1.25**" in body(docblocks.fill(new, changed), table)
    with pytest.raises(ValueError, match="table-99"):
        docblocks.fill("<!-- report:table-99 -->\n<!-- /report -->", rep)


def test_a_block_that_names_its_own_report_quotes_it_as_a_matrix():
    """A block ``<!-- report:TABLE SRC.json -->`` takes its rows from the report it names (the
    others still from the full one); a table the thesis did not run is a matrix, an experiment
    per row and a figure per column; a named report that is not there is one line."""
    full = json.loads(docblocks.REPORT.read_text())
    row = dict(full["rows"][0], table="generality", thesis=None, thesis_text="-")
    rows = [
        dict(row, experiment=e, title=e, figure=f, mean=m, ci_low=m - 0.1, ci_high=m + 0.1)
        for e, m0 in (("gen-a", 0.5), ("gen-b", 0.25))
        for f, m in (("runs solved", m0), ("cells", 10 * m0))
    ]
    own = dict(full, rows=rows, tables=["generality"], command="the own command")
    first = full["rows"][0]["table"]
    text = "<!-- report:generality docs/reports/g.json -->\n<!-- /report -->\n"
    text += f"<!-- report:{first} -->\n<!-- /report -->\n"
    asked = []
    new = docblocks.fill(text, full, named=lambda src: asked.append(src) or own)
    body = new.split("<!-- /report -->")[0]
    assert asked == ["docs/reports/g.json"] and "`docs/reports/g.md`" in body
    assert "the own command" in body and "| experiment | runs solved | cells |" in body
    assert "| gen-a | **0.50** [0.40, 0.60] | **5.00** [4.90, 5.10] |" in body
    assert "| gen-b | **0.25** [0.15, 0.35] | **2.50** [2.40, 2.60] |" in body
    other = new.split("<!-- /report -->")[1]
    assert full["command"] in other and "the own command" not in other
    with pytest.raises(ValueError, match="no such report; write it with python -m nsjax"):
        docblocks.fill(text, full)  # docs/reports/g.json is not in the repository
    assert report.own_table(rows) and not report.own_table(full["rows"])


def test_progress_says_the_runs_done_and_left_and_the_time_left(tmp_path, monkeypatch):
    """``Progress``: after each run, [done/total] (reused runs count as done), the runs left and
    the time left: the runs not started at their estimates, the runs in training at theirs less
    the time they have run, each scaled by the finished runs' walls over their estimates, over
    the runs at a time."""
    monkeypatch.setattr(schedule, "expected_wall", lambda config: config["est"])
    lines = []
    a, b, c, d = (
        jobs.Job(e, tmp_path, [], {"est": est})
        for e, est in zip(experiments.EXPERIMENTS, (100.0, 100.0, 40.0, 200.0), strict=False)
    )
    prog = schedule.Progress(total=5, todo=[a, b, c, d], procs=2, say=lines.append)
    # runs at a time are started the longest first (the equal a and b in their order)
    assert schedule.longest_first([c, a, d, b], prog.expected) == [d, a, b, c]
    prog.started(a, now=0.0)
    prog.started(b, now=0.0)
    a.wall_s = 50.0
    prog.finished(a, True, now=50.0)  # half its estimate: b is due now, c + d in 240 / 2 / 2
    assert lines[-1] == f"[2/5] {a.exp.name}: trained in 50 s; 3 runs left, about 60 s left"
    b.wall_s = 150.0
    prog.finished(b, False, now=150.0)  # 200 s against 200 s: c + d in 240 / 2
    assert lines[-1] == f"[2/5] {b.exp.name}: FAILED in 150 s; 2 runs left, about 2 min left"
    prog.started(c, now=150.0)
    prog.started(d, now=150.0)
    c.wall_s = 40.0
    prog.finished(c, True, now=190.0)  # d has run 40 s of its 200
    assert lines[-1] == f"[3/5] {c.exp.name}: trained in 40 s; 1 runs left, about 80 s left"
    d.wall_s = 100.0
    prog.finished(d, True, now=250.0)
    assert lines[-1] == f"[4/5] {d.exp.name}: trained in 100 s; 0 runs left"


def test_the_time_estimates_are_the_committed_reports_walls():
    """``expected_wall`` of every experiment of the committed full report lies within a factor
    1.6 of the run's wall there (the constants came from it; a change to a run's cost shows)."""
    rep = json.loads(docblocks.REPORT.read_text())
    if rep["profile"] != "full":
        pytest.skip(f"the committed report is the {rep['profile']} profile")
    exps = {e.name: e for e in experiments.EXPERIMENTS}
    walls = {r["experiment"]: r["wall_s"] for r in rep["rows"]}
    assert len(walls) >= 10
    for name, wall in walls.items():
        flags = experiments.train_flags(exps[name], "full", None, 0)
        est = schedule.expected_wall(reproduce.expected_config(flags, docblocks.REPORT.parent))
        assert 1 / 1.6 < wall / est < 1.6, (name, wall, est)


def test_a_line_on_the_run_in_training_every_minute_from_its_progress_file(tmp_path, monkeypatch):
    """``Progress.tick``: every ``every_s`` a line on the run in training, read from the
    metrics.jsonl that train.py appends after each chunk: its iteration and policy and the time
    left for it and for the suite; nothing while it has trained nothing new."""
    monkeypatch.setattr(schedule, "expected_wall", lambda config: config["est"])
    lines = []
    exp = experiments.EXPERIMENTS[0]
    job = jobs.Job(exp, tmp_path, [], {"iterations": 20, "policies": 2, "est": 400.0})
    later = jobs.Job(experiments.EXPERIMENTS[1], tmp_path, [], {"est": 560.0})
    prog = schedule.Progress(total=3, todo=[job, later], procs=1, say=lines.append, every_s=60)

    def rows(first, n):  # n iterations of 2 seeds, policy of each
        with open(tmp_path / rundir.METRICS, "a") as f:
            for i in range(first, first + n):
                for s in range(2):
                    f.write(json.dumps({"iteration": i, "seed": s, "policy": i // 20}) + "\n")

    prog.started(job, now=0.0)
    prog.tick(now=70.0)
    assert lines == []  # compiling: no row yet
    rows(0, 10)
    prog.tick(now=100.0)
    assert lines == []  # under a minute since the last tick
    prog.tick(now=140.0)
    # 10 of 40 iterations in 140 s: 420 s left for it; the one run not started at its
    # estimate (560 s, no run finished yet to scale it)
    assert lines == [
        f"{exp.name}: iteration 10/40, policy 1/2, 2 min in; "
        "about 7 min left for it, 16 min for the suite"
    ]
    prog.tick(now=240.0)
    assert len(lines) == 1  # nothing new to say
    rows(10, 20)
    with open(tmp_path / rundir.METRICS, "a") as f:
        f.write('{"iteration": 31, "se')  # a row being written is not read
    prog.tick(now=300.0)
    assert lines[-1] == (
        f"{exp.name}: iteration 30/40, policy 2/2, 5 min in; "
        "about 2 min left for it, 11 min for the suite"
    )
    job.wall_s = 400.0
    prog.finished(job, True)
    rows(30, 10)
    prog.tick(now=400.0)
    assert len(lines) == 3 and "trained" in lines[-1]  # a finished run is not watched
    # a resumed run: its pace counts the iterations of this invocation only, from those its
    # checkpoint kept (train.py --resume cuts metrics.jsonl back to them: 20 of 40 here)
    job.state = "resume"
    prog.started(job, now=1000.0)
    (tmp_path / rundir.METRICS).write_text("")
    rows(0, 20)
    assert schedule._left(job) == 0.5  # a run to resume is estimated by its part left
    prog.tick(now=1100.0)
    assert len(lines) == 3
    rows(20, 10)  # 10 iterations in 200 s: 10 left, 200 s; the run not started: 560 s
    prog.tick(now=1200.0)  # (the finished run took its estimate: the scale is 1)
    assert lines[-1] == (
        f"{exp.name}: iteration 30/40, policy 2/2, 3 min in; "
        "about 3 min left for it, 13 min for the suite"
    )


def test_between_policies_the_line_says_the_archive_work_and_the_time_left_counts_it(tmp_path):
    """``Progress.tick`` between two policies (phase.json active): a line on the archive's
    collection every minute, though metrics.jsonl does not move; after it, the pace leaves the
    collections out and the time left adds those to come at the mean of those done."""
    import time

    lines = []
    exp = experiments.EXPERIMENTS[0]
    job = jobs.Job(exp, tmp_path, [], {"iterations": 10, "policies": 4})
    prog = schedule.Progress(total=1, todo=[job], procs=1, say=lines.append, every_s=60)

    def rows(first, n):
        with open(tmp_path / rundir.METRICS, "a") as f:
            for i in range(first, first + n):
                f.write(json.dumps({"iteration": i, "seed": 0, "policy": i // 10}) + "\n")

    prog.started(job, now=0.0)
    rows(0, 10)
    ends = []
    phase = {"active": True, "policy": 0, "policies": 4, "started": time.time() - 120}
    rundir.write_phase(tmp_path, {**phase, "ends": ends})
    prog.tick(now=100.0)
    assert lines == [
        f"{exp.name}: policy 1/4 done; before policy 2: collecting the archive's data and "
        "training its AE, 2 min in"
    ]
    prog.tick(now=170.0)
    assert len(lines) == 2  # every minute, though no iteration moved
    ends.append({"policy": 0, "seconds": 200.0})
    rundir.write_phase(tmp_path, {**phase, "active": False, "ends": ends})
    rows(10, 10)
    prog.tick(now=400.0)
    # 20 iterations in 400 s, 200 of them the collection: 10 s an iteration, 20 left (200 s),
    # and 2 collections left at 200 s each
    assert lines[-1] == (
        f"{exp.name}: iteration 20/40, policy 2/4, 7 min in; "
        "about 10 min left for it, 10 min for the suite"
    )
    # the last policy: 15 more in 250 s, 5 left at 450 s / 35; no collection is left, though
    # phase.json (of a run begun before it existed) names only one of the three done
    rows(20, 15)
    prog.tick(now=650.0)
    assert lines[-1] == (
        f"{exp.name}: iteration 35/40, policy 4/4, 11 min in; "
        "about 64 s left for it, 64 s for the suite"
    )


def test_sigterm_in_a_host_callback_stops_the_suite_with_143_in_one_line(capsys):
    """``term_as_exit``: a SIGTERM whose SystemExit surfaces as another error (JAX raises the
    SystemExit of a handler that ran inside a host env's callback as its runtime error) ends
    the suite with exit code 143 and one line; other errors pass through untouched."""
    import os
    import signal

    def callback_then_jax():  # the handler runs inside the callback; JAX wraps what it raised
        try:
            os.kill(os.getpid(), signal.SIGTERM)  # (its handler runs before kill returns)
        except SystemExit as e:
            raise RuntimeError(f"CpuCallback error calling callback: SystemExit: {e}") from e

    with pytest.raises(SystemExit) as got:
        with suite_lib.term_as_exit():
            callback_then_jax()
    assert got.value.code == 143
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("reproduce: stopped by SIGTERM")
    with pytest.raises(ValueError, match="not a signal"):
        with suite_lib.term_as_exit():
            raise ValueError("not a signal")
    assert signal.getsignal(signal.SIGTERM) is not suite_lib._on_term  # the old one is back


def test_the_docs_quote_the_committed_report():
    """README.md's and docs/RESULTS.md's report blocks hold the committed
    docs/REPRODUCTION.json's rows (``python -m nsjax.cli.docblocks`` refreshes them)."""
    assert docblocks_cli.main(["--check"]) == 0
    texts = [d.read_text() for d in docblocks.DOCS]
    assert all(docblocks.BLOCK.search(t) for t in texts)


@pytest.mark.parametrize(
    "argv, what",
    [
        (["--only", "table-99"], "--only table-99: no such table"),
        (["--seeds", "0"], "--seeds 0"),
        (["--procs", "0"], "--procs 0"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(argv, what, tmp_path, capsys):
    out = tmp_path / "runs"
    assert reproduce.main(argv + ["--out", str(out), "--report", str(tmp_path / "R.md")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and what in err and err.startswith("error: ")
    assert not out.exists() and not (tmp_path / "R.md").exists()


def test_every_table_and_profile_makes_valid_configs(tmp_path):
    """Each experiment's flags, in each profile, make a config train.py accepts; --only and
    the tables cover the thesis's list."""
    assert set(experiments.TABLES) == {e.table for e in experiments.EXPERIMENTS}
    for exp in experiments.EXPERIMENTS:
        for profile in ("full", "quick", "tiny"):
            cfg = reproduce.expected_config(
                experiments.train_flags(exp, profile, None, 0), tmp_path / exp.name
            )
            assert cfg["seeds"] == (exp.seeds if profile == "full" else exp.quick_seeds)
            if profile == "full":  # the thesis's sizes (Table 10), else the env's declared
                table10 = {"maze": 100, "open-maze": 100, "swimmer": 200, "walker": 200, "ur5": 250}
                declared = table10.get(cfg["env"]) or RunConfig.for_env(cfg["env"]).iterations
                assert cfg["iterations"] == declared
        assert exp.figures and all(f.source for f in exp.figures)


def test_mean_ci():
    one = stats.mean_ci([3.0, 3.0, 3.0])
    assert one == stats.Interval(3.0, 3.0, 3.0, 3)
    x = [0.0, 1.0, 1.0, 2.0, 10.0]
    a, b = stats.mean_ci(x), stats.mean_ci(x)
    assert a == b  # a fixed RNG seed: the same interval every time
    assert a.mean == pytest.approx(2.8) and 0.0 <= a.low < a.mean < a.high <= 10.0 and a.n == 5
    wide, narrow = stats.mean_ci(x, level=0.99), stats.mean_ci(x, level=0.5)
    assert wide.low <= a.low and wide.high >= a.high and narrow.high - narrow.low < a.high - a.low
    left_out = stats.mean_ci([1.0, None, float("nan"), 3.0])
    assert left_out.n == 2 and left_out.mean == 2.0
    assert np.isnan(stats.mean_ci([None]).mean) and stats.mean_ci([]).n == 0
    with pytest.raises(ValueError):
        stats.mean_ci(x, level=1.0)


def test_a_profile_overrides_a_flag_in_place_never_names_it_twice():
    assert experiments.override(["--env", "maze", "--policies", "5"], ["--policies", "3"]) == [
        "--env",
        "maze",
        "--policies",
        "3",
    ]
    assert experiments.override(["--a", "1"], ["--hidden", "16", "8", "--b", "-1"]) == [
        "--a",
        "1",
        "--hidden",
        "16",
        "8",
        "--b",
        "-1",
    ]
    for exp in experiments.EXPERIMENTS:
        for profile in ("full", "quick", "tiny"):
            named = [f for f in experiments.train_flags(exp, profile, None, 0) if f[:2] == "--"]
            assert len(named) == len(set(named)), (exp.name, profile, named)


def test_a_check_run_never_replaces_the_published_report(tmp_path, capsys):
    """``--quick`` (or a partial run) aimed at docs/REPRODUCTION.md, by ``--publish`` or by
    ``--report``, is refused in one line before anything trains or is written; without either
    the report goes beside the runs."""
    before = docblocks.REPORT.read_bytes()
    for extra in (["--publish"], ["--report", str(docblocks.REPORT.with_suffix(".md"))]):
        code = reproduce.main(["--quick", *extra, "--out", str(tmp_path / "never")])
        assert code == 2
        err = capsys.readouterr().err
        assert "hold the full report" in err and err.count("\n") == 1
    code = reproduce.main(["--only", "swimmer", "--publish", "--out", str(tmp_path / "never")])
    assert code == 2 and "hold the full report" in capsys.readouterr().err
    assert not (tmp_path / "never").exists()
    assert docblocks.REPORT.read_bytes() == before
    ns = reproduce.parse_args(["--quick", "--out", str(tmp_path / "o")])
    assert ns.report == "" and not ns.publish


# --- the thesis-code arm (issue 36) ----------------------------------------------------------


def test_the_thesis_code_arm_adds_the_differences_that_apply(tmp_path):
    """``in_arm``: the default arm is the experiment itself; ``thesis-code`` puts in the code
    arm and the options of the experiment's mode (archive, LSTM-AE) and env (the UR5), under a
    name and run directory of its own, in every profile; fitness alone, and an experiment whose
    thesis-code run is another's, have none."""
    exps = {e.name: e for e in experiments.EXPERIMENTS}
    arm = {n: experiments.in_arm(e, "thesis-code") for n, e in exps.items()}
    assert arm["maze-none"] is None and arm["swimmer-none"] is None
    assert arm["maze-ae-p5-code"] is None  # maze-ae-p5's thesis-code run has its flags
    lstm, both, ur5 = arm["open-lstm-fit"], arm["open-both-fit-p10"], arm["ur5-ae-p8"]
    assert lstm.name == "open-lstm-fit-thesis-code" and lstm.default == "open-lstm-fit"
    assert lstm.arm == "thesis-code" and lstm.figures == exps["open-lstm-fit"].figures
    flags = " ".join(lstm.flags)
    assert "--lstm-score-window thesis --lstm-optimizer fresh" in flags
    assert "--alpha-fitness" not in flags  # the archive's options: not the LSTM-AE's
    flags = " ".join(both.flags)
    assert "--lstm-optimizer fresh" in flags and "--archive-windows stream" in flags
    assert "--alpha-reset code" in flags and "--no-archive-shuffle" in flags
    assert "--ur5-base thesis --ur5-collision-penalty 500" in " ".join(ur5.flags)
    code = experiments.override(exps["maze-ae-p5-code"].flags, ("--archive-windows", "stream"))
    assert list(arm["maze-ae-p5"].flags) == code
    assert experiments.in_arm(exps["maze-none"], "default") is exps["maze-none"]
    with pytest.raises(ValueError, match="--arm"):
        experiments.in_arm(exps["maze-none"], "literal")
    names = [e.name for e in experiments.EXPERIMENTS] + [a.name for a in arm.values() if a]
    assert len(names) == len(set(names))  # no two runs share a directory
    for a in filter(None, arm.values()):
        for profile in ("full", "quick", "tiny"):
            got = reproduce.expected_config(
                experiments.train_flags(a, profile, None, 0), tmp_path / a.name
            )
            base = reproduce.expected_config(
                experiments.train_flags(exps[a.default], profile, None, 0), tmp_path / a.name
            )
            assert got != base and got["seeds"] == base["seeds"]
            assert got["iterations"] == base["iterations"]  # the profile's sizes, both arms


def test_list_names_both_arms_and_a_bad_arm_is_refused(tmp_path, capsys):
    out = tmp_path / "never"
    argv = ["--only", "maze-lstm", "--arm", "thesis-code", "--list", "--out", str(out)]
    assert reproduce.main(argv) == 0
    listed = capsys.readouterr().out.splitlines()
    assert [line.split()[1] for line in listed] == [
        "maze-none",
        "maze-lstm",
        "maze-lstm-thesis-code",
    ]
    assert "--lstm-score-window thesis" in listed[2] and "--lstm" not in listed[1]
    # an arm's run alone, by its name: the default's (5.3 h for the UR5) is not trained with it
    assert reproduce.main(["--only", "ur5-ae-p8-thesis-code", "--list", "--out", str(out)]) == 0
    listed = capsys.readouterr().out.splitlines()
    assert [line.split()[1] for line in listed] == ["ur5-ae-p8-thesis-code"]
    assert "--ur5-base thesis" in listed[0]
    assert reproduce.main(["--only", "ur5-ae-p8-lstm-adam", "--out", str(out)]) == 2
    assert "no such table" in capsys.readouterr().err  # lstm-adam has no UR5 run
    with pytest.raises(SystemExit) as e:
        reproduce.main(["--arm", "literal", "--out", str(out)])
    assert e.value.code == 2 and "invalid choice" in capsys.readouterr().err
    assert not out.exists()


def test_each_difference_alone_is_an_arm_of_its_own(tmp_path, capsys):
    """The arms of one difference (issue 36): each puts in its flags only, where its term is
    in the mode (the archive's into ae and both, the LSTM-AE's into lstm and both); several
    arms in one command list each experiment's runs in order, under names of their own."""
    exps = {e.name: e for e in experiments.EXPERIMENTS}
    both, ae, lstm = exps["maze-both-p2"], exps["maze-ae-p5"], exps["open-lstm-fit"]
    added = lambda e, arm: [
        f for f in experiments.in_arm(e, arm).flags[len(e.flags) :]
    ]  # (override appends the flags the experiment does not have)
    assert added(both, "lstm-window") == ["--lstm-score-window", "thesis"]
    assert added(both, "lstm-adam") == ["--lstm-optimizer", "fresh"]
    assert added(ae, "archive-stream") == ["--archive-windows", "stream"]
    assert list(experiments.in_arm(ae, "code-stats").flags) == list(exps["maze-ae-p5-code"].flags)
    assert experiments.in_arm(lstm, "archive-stream") is None  # no archive in lstm
    assert experiments.in_arm(ae, "lstm-adam") is None and experiments.in_arm(lstm, "lstm-adam")
    assert experiments.in_arm(both, "archive-stream").name == "maze-both-p2-archive-stream"
    assert report._default_name("maze-both-p2-lstm-window") == "maze-both-p2"
    assert report._default_name("open-lstm-fit-thesis-code") == "open-lstm-fit"
    out = tmp_path / "never"
    argv = ["--only", "maze-both-p2", "--arm", "thesis-code", "archive-stream", "lstm-adam"]
    assert reproduce.main(argv + ["--list", "--out", str(out)]) == 0
    listed = [line.split()[1] for line in capsys.readouterr().out.splitlines()]
    assert listed == [
        "maze-both-p2",
        "maze-both-p2-thesis-code",
        "maze-both-p2-archive-stream",
        "maze-both-p2-lstm-adam",
    ]
    assert not out.exists()


def test_a_report_of_two_arms_puts_them_side_by_side(tmp_path):
    """``write_report`` with ``arms``: one line per figure, each arm's mean, interval and
    seeds in its own column; an experiment with no thesis-code run says so."""
    rep = json.loads(docblocks.REPORT.read_text())
    base = [r for r in rep["rows"] if r["table"] == "open-unique"]
    rows = []
    for r in base:
        rows.append(dict(r, arm="default", default_experiment=r["experiment"]))
        if r["experiment"] != "open-none-fit":
            rows.append(
                dict(
                    r,
                    arm="thesis-code",
                    default_experiment=r["experiment"],
                    experiment=r["experiment"] + "-thesis-code",
                    mean=1.25,
                    per_seed=[1.0, 1.5],
                    run_dir=r["run_dir"] + "-thesis-code",
                )
            )
    two = dict(rep, rows=rows, arms=["default", "thesis-code"], tables=["open-unique"])
    report.write_report(two, tmp_path / "R.md")
    md = (tmp_path / "R.md").read_text()
    assert "| default: mean [95% interval]; per seed | thesis-code: mean" in md
    lines = [x for x in md.splitlines() if x.startswith("| Open Maze")]
    assert len(lines) == len(base)  # one line per figure, not per run
    lstm = next(x for x in lines if x.startswith("| Open Maze, LSTM-AE + fitness |"))
    assert f"**{report._fmt(base[2]['mean'])}**" in lstm and "**1.25**" in lstm
    assert "1.00, 1.50" in lstm and "open-lstm-fit-thesis-code`" in lstm
    none = next(x for x in lines if x.startswith("| Open Maze, fitness only |"))
    assert "no difference applies" in none
    # one arm: the report as before, a column of means
    report.write_report(dict(rep, rows=base), tmp_path / "One.md")
    assert "thesis-code" not in (tmp_path / "One.md").read_text()


@pytest.mark.slow
def test_the_thesis_code_arm_end_to_end(tmp_path):
    """``--arm thesis-code`` on the tests' sizes: the default's run and the thesis-code run in
    their own directories, the latter's config with the differences, both in the report."""
    out, md = tmp_path / "runs", tmp_path / "R.md"
    argv = ["--tiny", "--only", "open-lstm-fit", "--procs", "1", "--no-plots"]
    assert (
        reproduce.main(argv + ["--arm", "thesis-code", "--out", str(out), "--report", str(md)]) == 0
    )
    rep = _read(md)
    assert rep["arms"] == ["default", "thesis-code"] and rep["runs_trained"] == 2
    assert {r["arm"] for r in rep["rows"]} == {"default", "thesis-code"}
    default = rundir.load(out / "open-lstm-fit").config.lstm
    thesis = rundir.load(out / "open-lstm-fit-thesis-code").config.lstm
    assert (default.lstm_score_window, default.lstm_optimizer) == ("nsjax", "persistent")
    assert (thesis.lstm_score_window, thesis.lstm_optimizer) == ("thesis", "fresh")
    assert "thesis-code: mean" in md.read_text()


def test_the_suite_on_a_local_ray_cluster_gives_the_local_pool_s_rows(suite, tmp_path):
    """``--executor ray``: a local Ray cluster (2 CPUs) trains the table's run as one Ray
    task, in a train.py child like the local pool's (the compile cache shared), and the
    report's rows are the local suite's."""
    out, report = tmp_path / "runs", tmp_path / "R.md"
    argv = ["--tiny", "--only", ONLY[0], "--executor", "ray", "--procs", "2", "--no-plots"]
    assert reproduce.main(argv + ["--out", str(out), "--report", str(report)]) == 0
    rep, local = _read(report), suite[2]
    assert rep["runs_trained"] == 1 and rep["runs_failed"] == []
    assert (out / "logs" / f"{ONLY[0]}.log").is_file()  # the task's train.py log, as local
    rows = [r for r in local["rows"] if r["experiment"] == ONLY[0]]
    assert [r["per_seed"] for r in rep["rows"]] == [r["per_seed"] for r in rows]
    assert [r["mean"] for r in rep["rows"]] == [r["mean"] for r in rows]


def test_a_pool_trains_every_job_procs_at_a_time_and_returns_the_failed(tmp_path):
    """``train_all``'s pool path (the interface of TrainProcs and RayProcs; a fake pool here):
    every job started once, never more than ``procs`` at a time, unpinned, the failed one
    returned and named in a line."""
    from nsjax.cli.reproduce import expected_config

    made = []
    for e in [e for e in experiments.EXPERIMENTS if e.name in ONLY]:
        flags = experiments.train_flags(e, "tiny", None, 0)
        made.append(jobs.Job(e, tmp_path / e.name, flags, expected_config(flags, tmp_path)))

    class Pool:
        def __init__(self):
            self.live, self.started, self.most = {}, [], 0

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

        def start(self, slot, argv, log, mode="w"):
            self.live[slot] = argv
            self.started.append(argv)
            self.most = max(self.most, len(self.live))

        def poll(self, slot):
            return 3 if str(tmp_path / ONLY[1]) in self.live[slot] else 0

        def finish(self, slot):
            del self.live[slot]

    pool, lines = Pool(), []
    failed = schedule.train_all(
        made, 1, tmp_path, tmp_path / "logs", lines.append, None, make_pool=lambda: pool
    )
    assert [j.exp.name for j in failed] == [ONLY[1]] and pool.most == 1
    assert len(pool.started) == 2 and not any("--pin" in a for a in pool.started)
    assert [j.trained for j in made] == [True, False]
    assert any(f"{ONLY[1]}: train.py exited with 3" in line for line in lines)


def test_a_run_that_reads_another_is_picked_with_it_and_trained_after_it(tmp_path):
    """``Experiment.needs``: --only picks the source with the run that blocks it, the --out
    goes into the flags, and the waves train the source first."""
    block = next(e for e in experiments.EXPERIMENTS if e.name == "sel-maze-block")
    picked = experiments.with_needs([block])
    assert [e.name for e in picked] == ["sel-maze-source", "sel-maze-block"]
    flags = experiments.train_flags(block, "full", None, 0, tmp_path)
    assert flags[flags.index("--block") + 1] == f"{tmp_path}/sel-maze-source:0"
    made = [jobs.Job(e, tmp_path / e.name, [], {}) for e in reversed(picked)]
    assert [[j.exp.name for j in w] for w in schedule.waves(made)] == [
        ["sel-maze-source"],
        ["sel-maze-block"],
    ]
    free = [jobs.Job(e, tmp_path / e.name, [], {}) for e in experiments.EXPERIMENTS[:3]]
    assert schedule.waves(free) == [free]  # nothing needed: one wave


def test_the_generality_table_draws_a_coverage_figure_per_task(tmp_path, monkeypatch):
    """``report.coverage_figures``: one figure per task, a curve per mode (labelled with its
    policies), from each run's per-seed coverage curves; a run without curves is left out."""
    from nsjax.analysis import plots

    exps = {e.name: e for e in experiments.EXPERIMENTS}
    drawn = {}
    monkeypatch.setattr(
        plots,
        "plot_coverage_comparison",
        lambda c, path, task: drawn.setdefault(path.name, (task, c))[1],
    )
    row = lambda *c: {"coverage_trajectories_curve": np.asarray(c)}
    results = [
        (
            jobs.Job(exps["gen-ls-hard-none"], tmp_path, [], {}),
            {"per_seed": [row(1, 2), row(1, 3)]},
        ),
        (jobs.Job(exps["gen-ls-hard-ae"], tmp_path, [], {}), {"per_seed": [row(2, 5), row(2, 4)]}),
        (jobs.Job(exps["gen-maze-knn"], tmp_path, [], {}), {"per_seed": [row(1, 1), row(1, 2)]}),
        (jobs.Job(exps["gen-mountaincar-knn"], tmp_path, [], {}), {"per_seed": [{}]}),
        (jobs.Job(exps["maze-lstm"], tmp_path, [], {}), {"per_seed": [row(1, 1)]}),
    ]
    paths = report.coverage_figures(results, tmp_path)
    assert paths == {
        "generality": [
            str(tmp_path / "generality-ls-hard-coverage.png"),
            str(tmp_path / "generality-maze-coverage.png"),
        ]
    }
    task, hard = drawn["generality-ls-hard-coverage.png"]
    assert task == "Lehman-Stanley hard maze" and list(hard) == ["none", "ae, 2 policies"]
    np.testing.assert_array_equal(np.asarray(hard["ae, 2 policies"]), [[2, 5], [2, 4]])
    assert list(drawn["generality-maze-coverage.png"][1]) == ["knn"]
    # the report shows them under their table
    rep = json.loads(docblocks.REPORT.read_text())
    rows = [dict(r, table="generality") for r in rep["rows"][:1]]
    report.write_report(dict(rep, rows=rows, table_figures=paths), tmp_path / "R.md")
    md = (tmp_path / "R.md").read_text()
    assert f"![generality-maze-coverage]({tmp_path / 'generality-maze-coverage.png'})" in md


def test_a_report_in_the_docs_links_a_committed_copy_of_its_table_figures(tmp_path):
    """``report.figure_link``: a report inside ``docs`` copies a table figure drawn beside the
    runs into ``docs/figures`` and links the copy relative to itself (the copy alone when the
    runs are gone, as in a fresh checkout); a report elsewhere links the drawing."""
    docs, runs = tmp_path / "docs", tmp_path / "runs"
    runs.mkdir()
    fig = runs / "generality-maze-coverage.png"
    fig.write_bytes(b"png-1")
    md = docs / "reports" / "R.md"
    assert report.figure_link(str(fig), md, docs) == "../figures/generality-maze-coverage.png"
    assert (docs / "figures" / fig.name).read_bytes() == b"png-1"
    fig.write_bytes(b"png-2")  # drawn again: the copy follows
    report.figure_link(str(fig), md, docs)
    assert (docs / "figures" / fig.name).read_bytes() == b"png-2"
    fig.unlink()  # the runs on another machine: the committed copy
    assert report.figure_link(str(fig), md, docs) == "../figures/generality-maze-coverage.png"
    assert report.figure_link(str(runs / "none.png"), md, docs) == str(runs / "none.png")
    assert report.figure_link(str(fig), tmp_path / "R.md", docs) == str(fig)
