"""Behaviour selection (--block) and mimicry (--mimic), thesis section 9.3: the blocked archive
at policy 0, the run's own copy of the chosen AEs (it resumes and evaluates without the
source), the mimic term's direction, and each bad input's one line.

One tiny blocked run (from a copy of the session's tiny_ae_run, one policy: the chunk program
is tiny_ae_run's, from the compile cache); the copy of the source is deleted once it trained."""

import json
import os
import shutil
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import AE_TINY, TINY

import envs.facts
from nsjax.analysis import frechet
from nsjax.analysis.evaluation import evaluate
from nsjax.analysis.selection import box_share
from nsjax.analysis.selection import selection as selection_of
from nsjax.cli import train
from nsjax.config import ArchiveConfig, LSTMConfig, RunConfig, SelectionConfig, parse_choice
from nsjax.driver import rundir, selection
from nsjax.novelty import archive as ar
from nsjax.novelty.mimic import MimicNovelty, mimic_score
from nsjax.rollout import Transition

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
#: tiny_ae_run's flags (2 seeds, open maze), one policy: its chunk program, from the cache
ARGS = ["--env", "open-maze", "--novelty", "ae", "--seeds", "2", *TINY, *AE_TINY]
ARGS += ["--policies", "1", "--checkpoint-every", "2"]


def _leaves_equal(a, b):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


@pytest.fixture(scope="module")
def blocked(tiny_ae_run, tmp_path_factory):
    """``(run, source)``: a one-policy ae run blocking policy 0 of a copy of tiny_ae_run, and
    what the source held (its archive, trajectories), read before the copy was deleted."""
    base = tmp_path_factory.mktemp("selection")
    src = base / "source"
    shutil.copytree(tiny_ae_run, src)
    out = base / "blocked"
    assert train.main([*ARGS, "--block", f"{src}:0", "--out", str(out)]) == 0
    source = {
        "archive": rundir.load_params(src, "archive"),
        "trajectories": rundir.read_trajectories(src),
        "metrics": rundir.load(src).metric("reward_mean"),
        "task": rundir.load(src).metric("task_reward_mean"),
    }
    shutil.rmtree(src)  # what follows reads only the run's own copy
    return out, source


def test_the_blocked_archive_holds_the_sources_ae_from_policy_0(blocked):
    out, source = blocked
    run = rundir.load(out)
    archive = rundir.load_params(out, "archive")
    assert list(np.asarray(archive["count"])) == [1, 1]  # the blocked AE, no AE of its own
    src_ae = jax.tree.map(lambda x: np.asarray(x)[0, 0], source["archive"]["params"])
    for s in range(2):  # every seed starts from seed 0's AE of policy 0
        _leaves_equal(jax.tree.map(lambda x, s=s: np.asarray(x)[s, 0], archive["params"]), src_ae)
    # it scores windows as the source's archive does
    windows = jax.random.normal(jax.random.key(0), (64, 8 * 4))
    stack = lambda t: jax.tree.map(lambda x: jnp.asarray(x)[None], t)
    new_ae = jax.tree.map(lambda x: np.asarray(x)[1, 0], archive["params"])
    mask = jnp.ones((1,), bool)
    np.testing.assert_array_equal(
        ar.archive_window_mse(stack(new_ae), mask, windows, (16, 8)),
        ar.archive_window_mse(stack(src_ae), mask, windows, (16, 8)),
    )
    # the archive's novelty and alpha apply from the first rollout of policy 0 on; the
    # source's policy 0 trained on the task reward alone
    size, alpha = run.metric("ae_archive_size"), run.metric("alpha")
    assert np.all(size[:, 0] == 1.0) and np.all(alpha[:, 0] == 0.5)
    reward, task = run.metric("reward_mean"), run.metric("task_reward_mean")
    assert np.all(np.abs(reward[:, 0] - task[:, 0]) > 1e-6)
    np.testing.assert_allclose(source["metrics"][:, 0], source["task"][:, 0], rtol=1e-6)


def test_the_copy_is_in_the_run_named_and_evaluated_without_the_source(blocked, tmp_path_factory):
    out, source = blocked
    info = json.loads((out / selection.CHOSEN_JSON).read_text())
    assert info["block"]["policies"] == [0] and info["block"]["slots"] == [0]
    assert rundir.read_summary(out)["chosen"] == info
    assert rundir.read_config(out).selection.block.endswith("source:0")
    record = selection.read(out)
    src_ae = jax.tree.map(lambda x: np.asarray(x)[0, :1], source["archive"]["params"])
    _leaves_equal(record.trees["block"]["params"], src_ae)
    tr = source["trajectories"]
    np.testing.assert_array_equal(record.trees["block"]["xy"][0], tr["policy_xy"][0, 0])
    # eval.py's rows: each policy's Frechet distance to the chosen trajectory
    result = evaluate(rundir.load(out))
    sel = result["selection"]
    assert sel["groups"]["block"]["paths"] is None  # the open maze has no outcome classifier
    new = rundir.read_trajectories(out)
    for s in range(2):
        want = frechet.frechet(
            new["policy_xy"][s, 0],
            tr["policy_xy"][0, 0],
            new["policy_len"][s, 0],
            tr["policy_len"][0, 0],
        )
        assert sel["per_seed"][s]["block"]["final"][0][0] == pytest.approx(float(want), 1e-5)
    # the figure of its policies beside the chosen one
    from nsjax.analysis.figures import write_figures

    figs = tmp_path_factory.mktemp("figures")
    assert "selection.png" in write_figures(rundir.load(out), result, figs)
    assert (figs / "selection.png").stat().st_size > 1000


def test_a_resume_reads_the_runs_own_copy_or_says_it_is_missing(blocked, tmp_path, capsys):
    out, _ = blocked
    cfg = rundir.read_config(out)
    own = selection.read(out).trees["block"]["params"]
    _leaves_equal(selection.chosen_of(cfg, out).blocked, own)
    copy = tmp_path / "lost"
    shutil.copytree(out, copy)
    (copy / rundir.SUMMARY).unlink()
    shutil.rmtree(copy / rundir.CHECKPOINTS / selection.CHOSEN)
    before = (copy / rundir.METRICS).read_text()
    assert train.main(["--resume", str(copy), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "its copy of them" in err and err.count("\n") == 1
    assert (copy / rundir.METRICS).read_text() == before


@pytest.mark.slow  # its own trace and compile-cache load (~15 s)
def test_a_blocked_run_resumes_from_its_own_copy(blocked, tmp_path, capsys):
    out, _ = blocked
    copy = tmp_path / "resumed"
    shutil.copytree(out, copy)
    (copy / rundir.SUMMARY).unlink()
    from nsjax.driver import checkpoint

    assert checkpoint.steps(copy) == [1, 3]  # after chunk 1, and at the end of the policy
    shutil.rmtree(checkpoint.root(copy) / "step_000003")  # back to iteration 2 of 4
    assert train.main(["--resume", str(copy), "--quiet"]) == 0
    rows = lambda p: [
        {k: v for k, v in json.loads(line).items() if k != "steps_per_second"}
        for line in (p / rundir.METRICS).read_text().splitlines()
    ]
    assert rows(copy) == rows(out)
    _leaves_equal(rundir.load_params(copy, "archive"), rundir.load_params(out, "archive"))
    assert rundir.read_summary(copy)["chosen"] == rundir.read_summary(out)["chosen"]


def _sine_ae():
    """A linear AE trained on windows of one behaviour, (sin, cos) of 0.4 t + phase: the
    windows of "its policy", whatever the phase."""
    module = ar.make_module(16, (16, 8))
    key_init, key_train, key_data = jax.random.split(jax.random.key(0), 3)

    @jax.jit
    def run():
        t = jnp.arange(8)[None, :, None] * 0.4
        phase = jax.random.uniform(key_data, (4800, 1, 1), maxval=2 * jnp.pi)
        own = jnp.concatenate([jnp.sin(t + phase), jnp.cos(t + phase)], -1).reshape(4800, 16)
        params = ar.torch_linear_params(module, key_init)
        return ar.train_autoencoder(module, params, own, key_train, 150, 32, 3e-3)[0]

    return run()


def test_the_mimic_score_is_higher_for_its_policys_own_windows():
    params = _sine_ae()
    cfg = RunConfig(
        env="probe",
        novelty="mimic",
        n_envs=2,
        archive=ArchiveConfig(window=8, archive_hidden=(16, 8), archive_precision="float32"),
        selection=SelectionConfig(mimic="src:0"),
    )
    term = MimicNovelty(cfg, 2, params)
    # env 0 steps through states of the AE's own behaviour, env 1 through random ones
    t = jnp.arange(32) * 0.4 + 1.0
    states_own = jnp.stack([jnp.sin(t), jnp.cos(t)], -1)
    states_rand = jax.random.uniform(jax.random.key(1), (32, 2), minval=-1.0, maxval=1.0)
    states = jnp.stack([states_own, states_rand], axis=1)  # [T, N, 2]
    zeros = jnp.zeros((32, 2))
    tr = Transition(*(zeros for _ in Transition._fields))._replace(next_obs=states, done=zeros)
    score_fn = jax.jit(term.score)
    state, first, weight, _ = score_fn(term.init(jax.random.key(0)), tr, 0)
    assert float(weight) == 0.5 and np.all(np.asarray(first)[:7] == 0)  # windows not yet full
    # the next rollout: every window full, mu and sigma of the first rollout's errors
    _, score, _, m = score_fn(state, tr, 1)
    score = np.asarray(score)
    assert score[:, 0].mean() > 0 > score[:, 1].mean()
    assert np.all(np.abs(score) < 1) and float(m["mimic_mu"]) > 0


def test_blocked_slots_and_both_modes_policy_0_weights():
    """``both`` with 2 blocked AEs: the archive has P - 1 + 2 slots, starts with them (count 2),
    and the LSTM-AE has its later weight from policy 0 on (its policy-0 weight stands in for an
    empty archive); AEs of another shape are refused."""
    from nsjax.novelty.chosen import Chosen
    from nsjax.novelty.modes import terms

    arch = ArchiveConfig(window=4, archive_hidden=(16, 8), archive_precision="float32")
    lstm_cfg = LSTMConfig(lstm_kernel="jax")
    cfg = RunConfig(env="probe", novelty="both", policies=2, n_envs=2, archive=arch, lstm=lstm_cfg)
    module = ar.make_module(4 * 2, (16, 8))
    keys = jax.random.split(jax.random.key(0), 2)
    new = jax.jit(jax.vmap(lambda k: ar.torch_linear_params(module, k)))
    blocked = jax.tree.map(np.asarray, new(keys))
    ae, lstm = terms(cfg, 2, Chosen(blocked=blocked))
    state = jax.jit(ae.init)(jax.random.key(1))
    assert ae.capacity == 3 and ae.n_blocked == 2 and int(state.count) == 2
    _leaves_equal(jax.tree.map(lambda x: x[:2], state.params), blocked)
    first_weight = lambda t: float(jax.jit(lambda k: t.weight(t.init(k)))(jax.random.key(0)))
    assert first_weight(lstm) == pytest.approx(1 / 3)
    assert first_weight(terms(cfg, 2)[1]) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="do not fit this archive"):
        terms(cfg, 3, Chosen(blocked=blocked))  # windows of 3 channels


def test_the_evaluation_labels_paths_where_the_env_classifies(tmp_path):
    """A Deceptive Maze run (test_eval's written run: seed 0 ends on the right path, its best
    iteration takes the left one; seed 1 ends on the left path) that blocked a left-path
    policy: the Frechet distance is 0 where a trajectory is the chosen one, and each path is
    labelled beside the chosen one's."""
    from test_eval import padded, write_run

    run_path = write_run(tmp_path / "maze")
    tr = rundir.read_trajectories(run_path)
    last = np.asarray([tr["eval_xy"].shape[1] - 1])
    rundir.write_trajectories(
        run_path,
        **tr,
        policy_iterations=last,
        policy_xy=tr["eval_xy"][:, last],
        policy_len=tr["eval_len"][:, last],
    )
    xy, n = padded("left")
    tree = {"params": {"w": np.zeros((1, 2))}, "xy": xy[None], "len": np.asarray([n], np.int32)}
    info = {"block": {"run": "src", "seed": 0, "policies": [0], "slots": [0]}}
    selection.write(run_path, selection.Record(None, {"block": tree}, info))
    sel = selection_of(rundir.load(run_path))
    assert sel["groups"]["block"]["paths"] == ["left"]
    s0, s1 = sel["per_seed"]
    assert (s0["final_paths"], s0["best_paths"]) == (["right"], ["left"])
    assert s0["block"]["best_in_chosen"] == [True] and s0["block"]["final_in_chosen"] == [False]
    assert s0["block"]["best"][0][0] == 0.0 and s0["block"]["final"][0][0] > 2.5
    assert s1["final_paths"] == ["left"] and s1["block"]["final"][0][0] == 0.0
    assert sel["aggregate"]["block"]["final_in_chosen"] == 1
    assert sel["aggregate"]["block"]["best_in_chosen"] == 1  # seed 1's best is "none"
    # the maze declares a dead end: where the chosen and the final behaviours spend their steps
    want = box_share(xy[None], [n], envs.facts.MAZE_DEAD_END)
    assert sel["groups"]["block"]["dead_end_share"] == want.tolist()
    assert len(s0["final_dead_end_share"]) == 1 and 0 <= sel["final_dead_end_share"] <= 1


def test_box_share_counts_the_valid_steps_inside_by_hand():
    xy = np.asarray(
        [[[0, 0], [0, -1], [2, 2], [0.5, 0.5]], [[0, 0], [5, 5], [0, 0], [0, 0]]], np.float32
    )
    got = box_share(xy, [4, 2], ((-0.5, 0.5), (-1.5, 0.5)))
    np.testing.assert_allclose(got, [3 / 4, 1 / 2])  # an edge counts; steps past the end do not


def test_choices_parse():
    assert parse_choice("runs/a:0,2") == ("runs/a", (0, 2))
    assert parse_choice("runs/a") == ("runs/a", None)
    assert parse_choice("c:/x:1") == ("c:/x", (1,))
    assert parse_choice("host:dir") == ("host:dir", None)


@pytest.mark.parametrize(
    "extra, needle",
    [
        (["--block", "{plain}"], "saved no linear AEs"),
        (["--block", "{src}:1"], "policy 1 is out of range"),
        (["--block", "{src}:0", "--window", "4"], "pass --window 8"),
        (["--block", "{src}:0", "--archive-channels", "0", "1"], "observation channels"),
        (["--block", "{src}", "--archive-hidden", "16", "4"], "pass --archive-hidden 16 8"),
        (["--block", "{src}", "--novelty", "lstm"], "--novelty lstm has no archive"),
        (["--block", "{src}", "--env", "maze"], "trained --env open-maze"),
        (["--block", "{src}", "--source-seed", "2"], "trained seeds 0..1"),
        (["--novelty", "mimic"], "needs --mimic RUN:POLICY"),
        (["--novelty", "mimic", "--mimic", "{src}"], "give one policy of one run"),
        (["--mimic", "{src}:0"], "not of --novelty ae"),
    ],
)
def test_bad_input_is_one_line(tiny_ae_run, extra, needle, tmp_path, capsys):
    from test_eval import write_run  # a finished run without an archive

    plain = write_run(tmp_path / "plain")
    extra = [a.format(src=tiny_ae_run, plain=plain) for a in extra]
    out = tmp_path / "never"
    assert train.main([*ARGS, *extra, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert needle in err and err.startswith("error: ") and err.count("\n") == 1, err
    assert not out.exists()


@pytest.mark.slow  # two processes' compiles and a mimic run's
def test_procs_and_mimic(blocked, tiny_ae_run, tmp_path):
    """--procs 2 gives the one-process blocked run's rows; a mimic run of the source's policy 0
    trains, its copy in the run, and its AE scores the policy's own windows (collected as its
    AE's were) better than uniform random windows of their range."""
    out, _ = blocked
    src = tmp_path / "source"
    shutil.copytree(tiny_ae_run, src)
    procs = tmp_path / "procs"
    cmd = [sys.executable, os.path.join(ROOT, "train.py"), *ARGS, "--block", f"{src}:0"]
    env = dict(os.environ, PYTHONPATH=ROOT)
    proc = subprocess.run(
        [*cmd, "--procs", "2", "--out", str(procs)], env=env, capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    rows = lambda p: [
        {k: v for k, v in json.loads(line).items() if k != "steps_per_second"}
        for line in (p / rundir.METRICS).read_text().splitlines()
    ]
    for a, b in zip(rows(out), rows(procs), strict=True):
        assert a.keys() == b.keys()
        for k in a:
            np.testing.assert_allclose(a[k], b[k], rtol=2e-4, atol=1e-6, err_msg=k)
    assert (procs / selection.CHOSEN_JSON).is_file()
    assert json.loads((procs / "procs" / "p1.json").read_text())["selection"]["copied"]

    mimic = tmp_path / "mimic"
    margs = [a if a != "ae" else "mimic" for a in ARGS]
    assert train.main([*margs, "--mimic", f"{src}:0", "--out", str(mimic)]) == 0
    run = rundir.load(mimic)
    assert np.all(np.isfinite(run.metric("mimic_score_mean")))
    assert "mimic" in evaluate(run)["selection"]["groups"]

    from nsjax import config as config_lib
    from nsjax import ppo

    cfg = rundir.read_config(src)
    env = config_lib.make_env(cfg)
    nets = ppo.make_networks(cfg.ppo, env.action_size)
    actor = jax.tree.map(lambda x: x[0, 0][None], rundir.load_params(src, "policies"))
    ae = selection.read(mimic).chosen.mimic
    windows = jax.jit(lambda a, k: ar.collect_windows(env, nets, a, k, 64, 8, 32))(
        actor, jax.random.key(1)
    )[0]
    w = np.asarray(windows)
    rand = np.random.default_rng(0).uniform(w.min(0), w.max(0), w.shape).astype(np.float32)
    term = MimicNovelty(cfg, env.observation_size, ae)
    x_own = float(ar.window_mse(term.module, ae, w).mean())
    x_rand = float(ar.window_mse(term.module, ae, rand).mean())
    mu, sigma = (x_own + x_rand) / 2, abs(x_rand - x_own)
    assert float(mimic_score(x_own, mu, sigma)) > 0 > float(mimic_score(x_rand, mu, sigma))


def test_against_measures_a_run_that_chose_nothing_against_the_same_policies(tiny_ae_run):
    """eval.py --against: any run measured against an earlier run's policies, as a --block run
    is against its blocked ones; a policy's own trajectory is at distance 0 from itself."""
    run = rundir.load(tiny_ae_run)
    assert selection_of(run) is None  # it chose nothing
    sel = selection_of(run, f"{tiny_ae_run}:0", against_seed=1)
    g = sel["groups"]["against"]
    assert (g["seed"], g["policies"], g["spec"]) == (1, [0], f"{tiny_ae_run}:0")
    d = [np.asarray(r["against"]["final"]) for r in sel["per_seed"]]  # [P][K] per seed
    assert d[1][0, 0] == pytest.approx(0.0, abs=1e-6)  # seed 1's policy 0 against itself
    tr = run.trajectories
    want = frechet.frechet(
        tr["policy_xy"][0, 1], tr["policy_xy"][1, 0], tr["policy_len"][0, 1], tr["policy_len"][1, 0]
    )
    assert d[0][1, 0] == pytest.approx(float(want), 1e-5)
    with pytest.raises(rundir.RunDirError, match="out of range"):
        selection_of(run, f"{tiny_ae_run}:7")


def test_archive_from_best_trains_the_ae_on_the_kept_best_actor(tiny_ae_run, tmp_path):
    """--archive-from best: policy 0's AE learns its best-evaluated actor's windows (not its
    last actors'), and the chosen trajectory a --block or --against takes is that actor's
    evaluation episode."""
    from conftest import TINY_AE_ARGS

    out = tmp_path / "best"
    assert train.main([*TINY_AE_ARGS, "--archive-from", "best", "--out", str(out)]) == 0
    last = rundir.load_params(tiny_ae_run, "archive")["params"]
    best = rundir.load_params(out, "archive")["params"]
    differs = [
        not np.array_equal(np.asarray(a)[:, 0], np.asarray(b)[:, 0])
        for a, b in zip(jax.tree.leaves(last), jax.tree.leaves(best), strict=True)
    ]
    assert any(differs)  # the same run but the AE's data: another AE
    summary = rundir.read_summary(out)
    tr = rundir.read_trajectories(out)
    for s in range(2):
        it = summary["seeds"][s]["policy_best_iteration"][0]
        tree, info = selection.against(rundir.read_config(out), f"{out}:0", s)
        np.testing.assert_array_equal(tree["xy"][0], tr["eval_xy"][s, it])
        assert tree["len"][0] == tr["eval_len"][s, it] and info["policies"] == [0]
