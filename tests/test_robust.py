"""Robust success from perturbed starts (nsjax.analysis.robust; eval.py --robust), on the MJX
maze with the ball started at the edge of the goal, where a 0.1 mm move decides success."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_eval import write_policies_run

import envs
from nsjax import config as config_lib
from nsjax import ppo
from nsjax.analysis import policy as policy_lib
from nsjax.analysis import robust
from nsjax.analysis import robust as robust_lib
from nsjax.cli import evaluate as eval_cli
from nsjax.config import PPOConfig
from nsjax.driver import rundir

GOAL = np.array([0.0, -4.0])
# 2e-5 m outside the goal's 0.45 m: a uniform move of up to 1e-4 m puts about 40% inside
EDGE = (0.0, -4.0 + 0.45 + 2e-5)


def _env(length=3):
    return envs.make("maze", episode_length=length, start=EDGE)


def _actor(push_y: float):
    """An actor whose mean action is (0, push_y) everywhere: zero weights, that head bias."""
    nets = ppo.make_networks(PPOConfig(), 2)
    actor = ppo.init_params(nets, jax.random.key(0), 4).actor
    actor = jax.tree.map(jnp.zeros_like, actor)
    head = actor["params"]["MLP_0"]["Dense_2"]
    head["bias"] = jnp.asarray([0.0, push_y])
    return nets, actor


@pytest.fixture(scope="module")
def rates():
    env = _env()
    nets, still = _actor(0.0)
    _, down = _actor(-1.0)
    actors = jax.tree.map(lambda a, b: jnp.stack([a, b]), still, down)

    @jax.jit
    def go(key):
        starts = robust.perturbed_starts(env, key, 64, 1e-4, "uniform")
        return starts.obs, robust.robust_success(env, nets, actors, starts, 3, key)

    return go(jax.random.key(1))


def test_robust_success_is_the_fraction_of_starts_that_reach_the_goal(rates):
    obs, success = rates
    obs, success = np.asarray(obs), np.asarray(success)
    delta = obs[:, :2] - np.asarray(EDGE)
    assert np.abs(delta).max() <= 1e-4 + 1e-6 and np.abs(delta).max() > 5e-5
    inside = np.linalg.norm(obs[:, :2] - GOAL, axis=1) <= 0.45
    assert 0.2 < inside.mean() < 0.6
    # the still actor reaches the goal from the starts inside it (float32: one may differ)
    assert np.sum(success[0] != inside) <= 1 and success.shape == (2, 64)
    assert success[1].mean() == 1.0  # pushing down reaches it from every start


def test_gaussian_starts_and_bad_noise():
    env = _env()
    obs = jax.jit(lambda k: robust.perturbed_starts(env, k, 256, 1e-4, "gaussian").obs)(
        jax.random.key(2)
    )
    sd = np.std(np.asarray(obs)[:, :2] - np.asarray(EDGE), axis=0)
    np.testing.assert_allclose(sd, 1e-4, rtol=0.2)
    with pytest.raises(ValueError, match="noise"):
        robust.perturbed_starts(env, jax.random.key(0), 2, 1e-4, "cauchy")


def _models_run(tmp_path, best_actor):
    """test_eval's 2-policy run (its best iteration 1) with saved actors: policy 0's best
    model ``best_actor``, every other one (its fastest, iteration 0, and last goal-reaching,
    2; the final ones; policy 1's best) still at the goal's edge."""
    run = write_policies_run(tmp_path / "run", best=(1, 5))
    _, still = _actor(0.0)
    pair = lambda a, b: jax.tree.map(lambda x, y: np.stack([x, y])[None], a, b)  # [1, 2, ...]
    rundir.save_params(run, "policies", pair(still, still))
    rundir.save_params(
        run,
        "models",
        {
            "best": pair(best_actor, still),
            "fastest": pair(still, still),
            "last": pair(still, still),
        },
    )
    summary = json.loads((run / rundir.SUMMARY).read_text())
    summary["seeds"][0].update(
        policy_fastest_goal_iteration=[0, -1], policy_last_goal_iteration=[2, -1]
    )
    rundir.write_summary(run, summary)
    return run


@pytest.mark.slow  # 12 s of MJX episodes; the counts' function: the test of the rates above
def test_eval_robust_counts(tmp_path, monkeypatch, capsys):
    """A 2-policy run: policy 0 reached the goal left (iterations 0, 2) and right (1); its best
    model (iteration 1, right) pushes to the goal from every start, its fastest and last
    (left) and the final ones sit still at the goal's edge: robust, only the right path
    counts."""
    run = _models_run(tmp_path, best_actor=_actor(-1.0)[1])
    monkeypatch.setattr(policy_lib, "run_env", lambda cfg: _env())
    monkeypatch.setattr(config_lib, "episode_length", lambda cfg: 3)
    assert eval_cli.main([str(run), "--no-plots", "--robust", "16"]) == 0
    text = capsys.readouterr().out
    assert "robust success from 16 starts" in text
    res = json.loads((run / "eval.json").read_text())
    (r,) = res["per_seed"]
    p0, p1 = r["robust_models"]
    assert set(p0) == {"final", "best", "fastest", "last"} and set(p1) == {"final", "best"}
    # (the moved episodes start below the corridors' gate: they name no path of their own)
    assert p0["best"] == {"iteration": 1, "path": "right", "robust_path": "none", "success": 1.0}
    assert p0["fastest"]["path"] == "left" and p0["fastest"]["success"] < 0.5
    assert r["distinct_paths_thesis"] == 2 and r["distinct_paths_thesis_robust"] == 1
    assert r["distinct_paths_robust"] == 0
    # the run's best actor (iteration 1) is policy 0's best model: it succeeds robustly
    assert r["robust_best"] == 1.0 and r["robust_best_held"] == 1.0
    assert "best actor succeeds robustly: 1.00 [0.03, 1.00] of 1" in text
    assert res["aggregate"]["intervals"]["distinct_paths_thesis_robust"]["mean"] == 1.0


def test_eval_robust_refuses_other_envs(tmp_path, capsys):
    run = write_policies_run(tmp_path / "run")
    cfg = json.loads((run / rundir.CONFIG).read_text())
    cfg["env"] = "open-maze"
    (run / rundir.CONFIG).write_text(json.dumps(cfg))
    assert eval_cli.main([str(run), "--no-plots", "--robust", "4"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --robust takes a run of an env with a goal")
    assert not (run / "eval.json").exists()


@pytest.mark.slow  # its own MJX compile (~50 s on the loaded 2-core machine); the split's
# arithmetic is tested by test_archive_options.py::test_channel_errors_add_up_to_the_archives_error
def test_eval_dead_end_split(tmp_path, monkeypatch, capsys):
    """Policy 1's final actor sits still in the dead end: its 9 windows of an episode of 40
    steps are all there; x and its parts against the one archived AE, and eq. 15's score
    with the recorded mu 0.05 and sigma 0.02, by hand."""
    from nsjax.novelty import archive as ar

    run = write_policies_run(tmp_path / "run")
    cfg = rundir.load(run).config
    _, still = _actor(0.0)
    pair = jax.tree.map(lambda x: np.stack([x, x])[None], still)
    rundir.save_params(run, "policies", pair)
    term = ar.ArchiveNovelty(cfg.archive, 4, cfg.n_envs, 1)
    params = jax.tree.map(lambda x: x[None], term.init(jax.random.key(3)).params)  # [1, 1, ...]
    rundir.save_params(run, "archive", {"params": params, "count": np.ones((1,), np.int32)})
    monkeypatch.setattr(
        policy_lib, "run_env", lambda c: envs.make("maze", episode_length=40, start=(0.0, -1.0))
    )
    monkeypatch.setattr(config_lib, "episode_length", lambda c: 40)
    assert eval_cli.main([str(run), "--no-plots", "--dead-end"]) == 0
    assert "the archive at the dead end" in capsys.readouterr().out
    (row,) = json.loads((run / "eval.json").read_text())["dead_end"]
    assert row["policy"] == 1 and row["windows"] == 9 and row["dead_end_windows"] == 9
    assert row["x_position"] + row["x_velocity"] == pytest.approx(row["x"], rel=1e-5)
    window = jnp.tile(jnp.asarray([0.0, -1.0, 0.0, 0.0]), 32)[None]
    one = jax.tree.map(lambda x: x[0, 0], params)
    x = float(ar.window_mse(term.module, one, window)[0])
    assert row["x"] == pytest.approx(x, rel=1e-4)
    assert row["score"] == pytest.approx(2 / (1 + np.exp(-(x - 0.05) / 0.02)) - 1, abs=1e-4)
    assert row["score_elsewhere"] is None


def test_a_model_that_missed_the_exact_start_counts_by_its_moved_starts():
    """``--best-by success`` may keep an actor whose recorded episode (the exact start) missed
    the goal: robust, it counts for the path most of its moved episodes took."""
    LR = ("left", "right")  # the maze's outcomes, in its order
    assert robust_lib.robust_path(["none", "right", "left", "right"], LR) == "right"
    assert robust_lib.robust_path(["left", "right"], LR) == "left"  # a tie: left first
    assert robust_lib.robust_path(["none", "none"], LR) == "none"
    assert robust_lib.counted_path({"path": "left", "robust_path": "right"}) == "left"
    assert robust_lib.counted_path({"path": "none", "robust_path": "right"}) == "right"


def test_best_rate_is_the_rate_of_the_policy_model_saved_at_the_run_s_best_iteration():
    """Seed rows by hand: two policies of 10 iterations; the run's best actor is policy 1's
    best (iteration 12), or policy 0's final (9) when that was its best; else none re-run."""
    table = [
        {"final": {"iteration": 9, "success": 0.25}, "best": {"iteration": 3, "success": 0.75}},
        {"final": {"iteration": 19, "success": 0.0}, "best": {"iteration": 12, "success": 0.5}},
    ]
    assert robust.best_rate(table, 12) == 0.5
    assert robust.best_rate(table, 3) == 0.75
    assert robust.best_rate(table, 9) == 0.25
    assert robust.best_rate(table, 5) is None


def test_robust_applies_to_an_env_with_a_goal_and_a_movable_start():
    """Asked of the env's facts: the mazes with a goal (paths named or not), not the Open Maze
    (no goal) nor a host env (no start nsjax.starts moves)."""
    from nsjax.config import env_info

    assert robust.applies(env_info("maze", "mjx")) and robust.applies(env_info("ls-hard", "mjx"))
    assert not env_info("ls-hard", "mjx").outcomes  # no path classes: counts left out
    assert not robust.applies(env_info("open-maze", "mjx"))
    assert not robust.applies(envs.base.NSEnv)


def test_the_generality_table_reads_robust_success_where_its_env_has_it():
    """Its runs are evaluated with --robust; the figure is a rate of the seeds that have the
    re-run (a MountainCar row has none: no rate, not a zero)."""
    from nsjax.reproduction import experiments, report

    gen = [e for e in experiments.EXPERIMENTS if e.table == "generality"]
    assert len(gen) == 20 and all(e.robust == experiments.GENERALITY_ROBUST for e in gen)
    fig = next(f for f in gen[0].figures if "robustly" in f.label)
    rows = [{"robust_best_held": 1.0}, {"robust_best_held": 0.0}, {"robust_best_held": 1.0}]
    ci = report.interval(fig, [fig.value(r) for r in rows])
    assert (ci.mean, ci.n) == (2 / 3, 3) and 0.09 < ci.low < 0.1 and 0.99 < ci.high <= 1.0
    assert report.interval(fig, [fig.value({}) for _ in range(3)]).n == 0


def test_robust_without_outcome_classes_gives_the_best_actor_s_rate(tmp_path, monkeypatch):
    """An env with a goal and a movable start but no path classes (the Lehman-Stanley mazes):
    no Table 12 counts, the run's best actor's rate (policy 0's best model, iteration 1) and
    the rate of runs whose best succeeds robustly; the episodes faked (their rates: the
    models' order), the aggregation real, with no intervals before it."""
    run = _models_run(tmp_path, best_actor=_actor(0.0)[1])
    facts = config_lib.env_info("ls-hard", "mjx")
    monkeypatch.setattr(policy_lib, "run_facts", lambda cfg: facts)
    fake = lambda cfg, f, actors, n, scale, noise: (
        np.linspace(0.0, 1.0, jax.tree.leaves(actors)[0].shape[0]),
        ["none"] * jax.tree.leaves(actors)[0].shape[0],
    )
    monkeypatch.setattr(robust_lib, "_from_moved_starts", fake)
    result = {"per_seed": [{"seed": 0}], "aggregate": {}}
    robust_lib.robust(rundir.load(run), result, 4, 1e-4, "uniform")
    (r,) = result["per_seed"]
    best = r["robust_models"][0]["best"]
    assert best["iteration"] == 1 and r["robust_best"] == best["success"]
    assert r["robust_best_held"] == float(best["success"] >= robust_lib.ROBUST_LEVEL)
    assert "distinct_paths_robust" not in r
    assert result["aggregate"]["intervals"]["robust_best"]["n"] == 1
