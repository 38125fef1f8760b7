"""A robust choice of the kept (best) policy (issue 20, beyond the thesis): ``--eval-start-noise``
moves the evaluation episodes' starts (nsjax.starts), ``--best-by success`` keeps the actor whose
evaluation reached the goal most often (nsjax.trainer.update_best)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from nsjax import ppo, starts
from nsjax.analysis import robust
from nsjax.cli import train
from nsjax.config import ArchiveConfig, LSTMConfig, PPOConfig, RunConfig
from nsjax.novelty import archive as ar
from nsjax.novelty.modes import validate
from nsjax.trainer import best_of_policies, make_train, no_best, update_best

SCALE = 1e-3
N_EVAL = 4
LENGTH = 16


#: a maze without walls (it compiles in seconds), the start 0.5 mm outside the goal's edge:
#: about a quarter of the starts moved by up to 1 mm begin in the goal
OPEN_GOAL = [["r", "g"]]
EDGE = (0.5 - 0.45 - 5e-4, 0.0)


@pytest.fixture(scope="module")
def maze():
    return envs.make("maze", episode_length=LENGTH, maze_map=OPEN_GOAL, start=EDGE)


def test_evaluation_starts_move_every_episode_but_the_first(maze):
    key = jax.random.key(3)
    got, ref = jax.jit(
        lambda k: (
            starts.evaluation_starts(maze, k, 8, SCALE),
            robust.perturbed_starts(maze, k, 8, SCALE),
        )
    )(key)
    base = np.asarray(maze.start)
    obs, qpos = np.asarray(got.obs), np.asarray(got.pipeline_state.qpos)
    # episode 0: the env's own start, bit for bit; the others moved within the square
    assert np.array_equal(obs[0, :2], base) and np.array_equal(qpos[0], base)
    delta = obs[1:, :2] - base
    assert np.abs(delta).max() <= SCALE * (1 + 1e-3) and np.all(np.abs(delta).max(axis=1) > 0)
    assert len({tuple(r) for r in obs[:, :2].tolist()}) == 8  # 8 different starts
    np.testing.assert_allclose(qpos[:, :2], obs[:, :2], rtol=0, atol=1e-9)  # (XLA's fusions)
    np.testing.assert_array_equal(obs[:, 2:], 0.0)  # at rest
    # lanes 1.. are eval.py --robust's starts (one code: nsjax.starts.perturbed_starts)
    np.testing.assert_allclose(obs[1:], np.asarray(ref.obs)[1:], rtol=0, atol=1e-9)


def _cfg(**run):
    """Policy 1 of the archive on the maze, with the thesis's code's options that hand the
    evaluation episodes to the archive (mixed fitness, per-env statistics)."""
    archive = ArchiveConfig(
        window=4,
        archive_hidden=(16, 8),
        archive_batches=4,
        archive_batch_size=16,
        archive_actors=2,
        alpha_history=1,  # alpha steps from the second iteration: its fitness counts
        alpha_fitness="mixed",
        novelty_stats="per-env",
    )
    return RunConfig.for_env(
        "maze",
        novelty="ae",
        policies=2,
        iterations=2,
        n_envs=2,
        n_steps=LENGTH,
        ppo=PPOConfig(n_eval_episodes=N_EVAL, n_epochs=1),
        lstm=LSTMConfig(ae_train_steps=1),
        archive=archive,
        **run,
    )


@pytest.fixture(scope="module")
def steps(maze):
    """Two iterations of 2 seeds (vmapped) with the moved starts off and on, from one state."""
    trainers = {
        "off": make_train(_cfg(), maze),
        "on": make_train(_cfg(eval_start_noise=SCALE, best_by="success"), maze),
    }
    state = jax.jit(jax.vmap(trainers["off"].init))(jax.random.split(jax.random.key(0), 2))
    ae = state.novelty["ae"]  # an archive of one (untrained) AE: policy 1's scores
    state = state.replace(novelty={"ae": ae.replace(count=jnp.ones_like(ae.count))})
    first = {
        "off": state,  # on: the same state, its best compares success (init's only difference)
        "on": state.replace(best=jax.vmap(lambda a: no_best(a, "success"))(state.params.actor)),
    }
    out = {}
    for name, trainer in trainers.items():
        run_chunk = jax.jit(jax.vmap(trainer.run_chunk, (0, 0, None)), static_argnums=2)
        out[name] = run_chunk(first[name], jax.random.split(jax.random.key(1), 2), 2)
    return out


@pytest.mark.slow  # its fixture trains twice (29 s); the moved starts: the test above
def test_moved_starts_change_the_kept_actor_not_training(steps):
    """On: training (parameters, alpha, the archive's statistics, every metric of off) is off's
    bit for bit: alpha's fitness and the archive see episode 0, from the start; the kept actor
    is chosen on all the episodes (eval_starts_*)."""
    (off, off_info), (on, on_info) = steps["off"], steps["on"]
    same = lambda a, b: jax.tree.all(jax.tree.map(lambda x, y: np.array_equal(x, y), a, b))
    assert same(off.params, on.params) and same(off.novelty, on.novelty)
    assert same(off.env_state.obs, on.env_state.obs)
    for k, v in off_info.metrics.items():
        assert np.array_equal(v, on_info.metrics[k], equal_nan=True), k
    assert np.array_equal(off_info.eval_xy, on_info.eval_xy)
    m = on_info.metrics
    assert "eval_starts_return" not in off_info.metrics and off.best.eval_success is None
    # the moved episodes are other episodes: their mean return is not episode 0's
    assert np.all(np.asarray(m["eval_starts_return"]) != np.asarray(m["eval_return"]))
    # the kept actor: the better of the two iterations by (success, return) over all episodes
    ret, succ = np.asarray(m["eval_starts_return"]), np.asarray(m["eval_starts_success"])
    assert np.all(np.asarray(m["eval_success"]) == 0)  # the exact start misses the goal,
    assert np.any((succ > 0) & (succ < 1))  # some moved starts begin in it
    for s in range(2):
        it = int(np.lexsort((-np.arange(2), ret[s], succ[s]))[-1])
        assert int(on.best.iteration[s]) == it
        assert float(on.best.eval_return[s]) == ret[s, it]
        assert float(on.best.eval_success[s]) == succ[s, it]


def test_best_by_success_keeps_the_actor_that_reached_the_goal_most_often():
    #          (return, success) of iterations 0..5
    evals = [(1.0, 0.25), (9.0, 0.0), (0.5, 0.5), (0.7, 0.5), (0.6, 0.5), (50.0, 0.375)]
    by_return, by_success = (
        no_best({"w": jnp.float32(-1)}),
        no_best({"w": jnp.float32(-1)}, "success"),
    )
    seen = []
    for it, (r, s) in enumerate(evals):
        actor = {"w": jnp.float32(it)}
        by_return = update_best(by_return, actor, jnp.float32(r), it, jnp.float32(s))
        by_success = update_best(by_success, actor, jnp.float32(r), it, jnp.float32(s))
        seen.append(int(by_success.iteration))
    assert seen == [0, 0, 2, 3, 3, 3]  # higher success wins; an equal one needs a higher return
    assert float(by_success.actor["w"]) == 3 and float(by_success.eval_success) == 0.5
    assert int(by_return.iteration) == 5 and by_return.eval_success is None
    # the best of a run's policies ([P=3, S=2]) by the same rule
    bests = no_best({"w": jnp.zeros((3, 2))}, "success").replace(
        eval_return=np.array([[5.0, 1.0], [9.0, 2.0], [7.0, 3.0]]),
        eval_success=np.array([[0.5, 0.0], [0.25, 0.0], [0.5, 0.0]]),
    )
    assert best_of_policies(bests).tolist() == [2, 2]
    assert best_of_policies(bests.replace(eval_success=None)).tolist() == [1, 2]


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--eval-start-noise", "-0.0001"], "--eval-start-noise must be 0 (off) or a positive"),
        (["--eval-start-noise", "nan"], "--eval-start-noise must be 0 (off) or a positive"),
        (["--env", "swimmer", "--eval-start-noise", "1e-4"], "whose start is a planar ball"),
        (["--backend", "native", "--eval-start-noise", "1e-4"], "not --env maze --backend native"),
        (["--archive-start-noise", "-1"], "--archive-start-noise must be 0 (off) or a positive"),
        (["--env", "walker", "--archive-start-noise", "0.25"], "not --env walker --backend mjx"),
        (
            ["--env", "open-maze", "--best-by", "success"],
            "--best-by success needs an env with a goal",
        ),
        (["--no-fitness"], "--no-fitness applies to an env that takes it"),
        (
            ["--novelty", "both", "--policies", "2", "--novelty-weight", "0.3"],
            "--novelty-weight is the lstm mode's",
        ),
    ],
)
def test_bad_input_is_one_line(args, needle, tmp_path, capsys):
    out = tmp_path / "never"
    assert train.main(["--env", "maze", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert needle in err and err.startswith("error: ") and err.count("\n") == 1
    assert not out.exists()


def test_an_env_without_a_ball_is_refused():
    from probe_env import Probe

    with pytest.raises(ValueError, match="moves a planar ball's start") as e:
        starts.require_planar_ball(Probe())
    assert "\n" not in str(e.value)
    with pytest.raises(ValueError, match="--best-by must be one of"):
        validate(dataclasses.replace(RunConfig(), best_by="luck"))


def test_archive_start_noise_spreads_the_mean_action_windows(maze):
    """``--archive-start-noise``: the AE's mean-action collection, one path per actor without
    it, starts each env from its own moved start, so the windows differ between envs; the
    first states sit near the unmoved ones (issue 20)."""
    nets = ppo.make_networks(PPOConfig(), maze.action_size)
    actor = ppo.init_params(nets, jax.random.key(0), maze.observation_size).actor
    actors = jax.tree.map(lambda a: a[None], actor)  # one actor
    scale = SCALE / 10  # the fixture's start is 0.5 mm from the goal: none moves into it
    collect = jax.jit(
        lambda k, s: ar.collect_windows(maze, nets, actors, k, 16, 4, LENGTH, False, None, (), s),
        static_argnums=1,
    )
    key = jax.random.key(1)
    still = np.asarray(collect(key, 0.0)[0]).reshape(4, 4, 4, 4)  # [window, env, step, obs]
    moved = np.asarray(collect(key, scale)[0]).reshape(4, 4, 4, 4)
    assert np.array_equal(still, np.broadcast_to(still[:, :1], still.shape))  # one path, 4 times
    assert len({r.tobytes() for r in moved.reshape(16, -1)}) == 16
    gap = np.abs(moved[0, :, 0, :2] - still[0, :, 0, :2]).max(axis=1)  # after the first step
    assert np.all(gap > 0) and gap.max() <= 3 * scale
