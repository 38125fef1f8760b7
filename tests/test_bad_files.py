"""Damaged run-directory files: ``eval.py`` refuses each with one line and exit 2, and leaves
every file as it was (a small fake run directory from test_eval.py; no training)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from test_eval import S, write_run

from nsjax.cli import evaluate as eval_cli
from nsjax.driver import rundir


def files(run: Path) -> dict[str, bytes]:
    """Every file under the run directory, by relative path, with its bytes."""
    return {str(p.relative_to(run)): p.read_bytes() for p in sorted(run.rglob("*")) if p.is_file()}


def truncate(path: Path, keep: float = 0.5) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])


def overwrite(path: Path, at: int, junk: bytes) -> None:
    data = bytearray(path.read_bytes())
    data[at : at + len(junk)] = junk
    path.write_bytes(bytes(data))


def metrics_cut_short(run: Path) -> None:
    p = run / rundir.METRICS
    p.write_bytes(p.read_bytes()[:-20])  # the last row loses its end and its newline


def metrics_garbage_line(run: Path) -> None:
    p = run / rundir.METRICS
    lines = p.read_text().splitlines(keepends=True)
    lines[2] = "\x00\x00garbage{{\n"
    p.write_text("".join(lines))


def metrics_bad_seed(run: Path) -> None:
    with open(run / rundir.METRICS, "a") as fh:
        fh.write(json.dumps({"iteration": 0, "seed": S + 3, "eval_return": 1.0}) + "\n")


def config_not_runconfig(run: Path) -> None:
    d = json.loads((run / rundir.CONFIG).read_text())
    d["no_such_field"] = 1
    (run / rundir.CONFIG).write_text(json.dumps(d))


# (damage, the words the error line must hold)
CASES = {
    "trajectories truncated": (
        lambda r: truncate(r / rundir.TRAJECTORIES),
        ["trajectories.npz is damaged", "BadZipFile", "train the run again"],
    ),
    "trajectories header overwritten": (
        lambda r: overwrite(r / rundir.TRAJECTORIES, 200, b"\x00" * 60),
        ["trajectories.npz is damaged", "not a readable .npz", "train the run again"],
    ),
    "trajectories garbage": (
        lambda r: (r / rundir.TRAJECTORIES).write_bytes(b"not an archive" * 20),
        ["trajectories.npz is damaged", "not a readable .npz"],
    ),
    "trajectories empty": (
        lambda r: (r / rundir.TRAJECTORIES).write_bytes(b""),
        ["trajectories.npz is damaged"],
    ),
    "metrics last line cut short": (
        metrics_cut_short,
        ["metrics.jsonl is damaged", f"its last line, line {S * 6}, is cut short", "sed -i '$d'"],
    ),
    "metrics garbage line": (
        metrics_garbage_line,
        ["metrics.jsonl is damaged", "line 3 is not a metrics row", "remove or repair line 3"],
    ),
    "metrics seed out of range": (
        metrics_bad_seed,
        ["metrics.jsonl is damaged", f"seed {S + 3} is not in 0..{S - 1}"],
    ),
    "config truncated": (
        lambda r: truncate(r / rundir.CONFIG),
        ["config.json is damaged", "not valid JSON", "train the run again"],
    ),
    "config binary garbage": (
        lambda r: (r / rundir.CONFIG).write_bytes(b"\xff\xfe\x00garbage"),
        ["config.json is damaged"],
    ),
    "config not a RunConfig": (
        config_not_runconfig,
        ["config.json is damaged", "not a RunConfig", "no_such_field", "another nsjax version"],
    ),
    "summary truncated": (
        lambda r: truncate(r / rundir.SUMMARY, 0.7),
        ["summary.json is damaged", "not valid JSON", "train the run again"],
    ),
    "summary not an object": (
        lambda r: (r / rundir.SUMMARY).write_text("[1, 2]\n"),
        ["summary.json is damaged", "not an object"],
    ),
}


def assert_refused(capsys, argv, words, before, run):
    assert eval_cli.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("error: "), err
    for w in words:
        assert w in err[0], (w, err[0])
    assert files(run) == before, "a refused run directory was changed"


@pytest.mark.parametrize("case", list(CASES))
def test_damaged_file_refused(case, tmp_path, capsys):
    run = write_run(tmp_path / "run")
    damage, words = CASES[case]
    damage(run)
    before = files(run)
    assert_refused(capsys, [str(run), "--no-plots"], words, before, run)
    with pytest.raises(rundir.RunDirError):
        rundir.load(run)
    assert files(run) == before


def test_earlier_eval_output_kept(tmp_path, capsys):
    """A directory evaluated once, then damaged: the refusal keeps the first eval.json."""
    run = write_run(tmp_path / "run")
    assert eval_cli.main([str(run), "--no-plots"]) == 0
    assert (run / "eval.json").is_file()
    truncate(run / rundir.TRAJECTORIES)
    before = files(run)
    capsys.readouterr()
    assert_refused(capsys, [str(run), "--no-plots"], ["trajectories.npz is damaged"], before, run)


def params_tree():
    w = np.arange(S * 3, dtype=np.float32).reshape(S, 3)
    return {"actor": {"params": {"w": w}}, "critic": {"params": {"w": w + 1}}}


def damage_checkpoint(ckpt: Path, how: str) -> None:
    if how == "truncated":  # every file of the checkpoint cut to a few bytes
        for p in ckpt.rglob("*"):
            if p.is_file():
                p.write_bytes(p.read_bytes()[:5])
    elif how == "emptied":
        for p in sorted(ckpt.rglob("*"), reverse=True):
            p.unlink() if p.is_file() else p.rmdir()
    elif how == "a file":
        import shutil

        shutil.rmtree(ckpt)
        ckpt.write_text("not a directory")


@pytest.mark.parametrize("how", ["truncated", "emptied", "a file"])
def test_damaged_checkpoint_refused(how, tmp_path, capsys):
    """--gif reads checkpoints/final: a damaged one is refused before anything is written."""
    run = write_run(tmp_path / "run")
    rundir.save_params(run, "final", params_tree())
    damage_checkpoint(run / rundir.CHECKPOINTS / "final", how)
    before = files(run)
    words = ["checkpoints/final", "train the run again"]
    words += [] if how == "emptied" else ["is damaged"]
    assert_refused(capsys, [str(run), "--no-plots", "--gif"], words, before, run)
    assert not (run / "eval.json").exists()


def test_good_checkpoint_still_loads(tmp_path):
    """The readers refuse only what is damaged: a sound checkpoint beside a damaged one loads."""
    run = write_run(tmp_path / "run")
    rundir.save_params(run, "final", params_tree())
    rundir.save_params(run, "best", params_tree()["actor"])
    damage_checkpoint(run / rundir.CHECKPOINTS / "best", "truncated")
    with pytest.raises(rundir.RunDirError, match="is damaged"):
        rundir.load_params(run, "best")
    got = rundir.load_params(run, "final")
    np.testing.assert_array_equal(
        got["critic"]["params"]["w"], params_tree()["critic"]["params"]["w"]
    )
