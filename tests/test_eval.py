"""eval.py on a small fake run directory written with nsjax.driver.rundir's writers."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from test_metrics import through

from nsjax import config as config_lib
from nsjax.analysis import policy as policy_lib
from nsjax.cli import evaluate as eval_cli
from nsjax.driver import rundir

S, ITERS, N, T = 2, 6, 4, 600


START, GOAL = (0.0, 2.0), (0.0, -4.0)
PATHS = {
    "left": through(START, (0, 3), (-6, 3), (-6, -3), (0, -3), GOAL),
    "right": through(START, (0, 3), (6, 3), (6, -3), (0, -3), GOAL),
    "none": through(START, (0, -1)),
}
# the snapshots' trajectories of each seed
PLAN = [["none", "left", "right"], ["none", "none", "left"]]


def padded(name):
    xy = PATHS[name]
    return np.pad(xy, ((0, T - len(xy)), (0, 0)), mode="edge"), len(xy)


def summary_json(best: list[list[int]], ret, has_success=True, **times) -> dict:
    """A summary.json of ``nsjax.driver.summary.Summary``'s schema: seed s's policies' best
    iterations ``best[s]`` (its run's best: the first), returns from ``ret [S, iterations]``,
    the rest zeros."""
    from nsjax.driver.summary import SeedSummary, Summary

    seeds = [
        SeedSummary(
            seed=s,
            final_eval_return=float(ret[s][-1]),
            final_eval_success=0.0,
            best_eval_return=float(ret[s][its[0]]),
            best_iteration=int(its[0]),
            best_eval_success=0.0,
            first_success_iteration=None,
            first_eval_success_iteration=None,
            policy_best_iteration=[int(i) for i in its],
        )
        for s, its in enumerate(best)
    ]
    return Summary(
        env="maze",
        novelty="lstm",
        seeds=seeds,
        iterations=len(ret[0]) // len(best[0]),  # per policy
        policies=len(best[0]),
        policy_info=[],
        env_steps=0,
        steps_per_second=times.get("steps_per_second", 0.0),
        run_seconds=0.0,
        compile_seconds=times.get("compile_seconds", 0.0),
        has_success=has_success,
        device="cpu",
        devices=1,
    ).to_json()


def write_run(path: Path, summary: bool = True) -> Path:
    cfg = config_lib.RunConfig.for_env(
        "maze", seeds=S, iterations=ITERS, n_envs=N, n_steps=T, n_snapshots=3, out=str(path)
    )
    snap = np.asarray(config_lib.snapshot_iterations(cfg))
    assert list(snap) == [1, 3, 5]
    rundir.create(path)
    rundir.write_config(path, cfg)
    eval_xy = np.zeros((S, ITERS, T, 2), np.float32)
    eval_len = np.zeros((S, ITERS), np.int32)
    rows = []
    for s in range(S):
        for it in range(ITERS):
            k = np.searchsorted(snap, it)  # the snapshot at or after this iteration
            name = PLAN[s][k] if it in snap else "none"
            eval_xy[s, it], eval_len[s, it] = padded(name)
            rows.append(
                {
                    "iteration": it,
                    "seed": s,
                    "eval_return": float(10 * s + it),
                    "eval_success": float(name != "none"),
                    "train_return": float(it),
                    "success_rate": 0.25 if (s == 0 and it >= 2) else 0.0,
                    "policy_loss": 0.1,
                    "lstm_loss": 1.0 / (it + 1),
                    "epsilon": float(np.exp(-0.01 * it)),
                    "novelty_mean": 0.0,
                    "steps_per_second": 1000.0,
                }
            )
    rundir.append_metrics(path, rows)
    rng = np.random.default_rng(0)
    rundir.write_trajectories(
        path,
        eval_xy=eval_xy,
        eval_len=eval_len,
        rollout_final_xy=rng.uniform(-6, 6, size=(S, ITERS, N, 2)).astype(np.float32),
        snapshot_iterations=snap,
        snapshot_xy=eval_xy[:, snap],
        snapshot_len=eval_len[:, snap],
    )
    if summary:
        ret = [[10.0 * s + it for it in range(ITERS)] for s in range(S)]
        rundir.write_summary(
            path,
            # each policy's best iteration: seed 0's is the "left" snapshot at 3
            summary_json(
                [[3 - 2 * s] for s in range(S)], ret, steps_per_second=1234.0, compile_seconds=5.0
            ),
        )
    return path


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    return write_run(tmp_path_factory.mktemp("runs") / "maze-lstm")


@pytest.fixture(scope="module")
def evaluated(run_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("eval-out")
    rc = eval_cli.main([str(run_dir), "--out", str(out)])
    assert rc == 0
    return out, json.loads((out / "eval.json").read_text())


def test_eval_json(evaluated, capsys):
    out, res = evaluated
    assert res["env"] == "maze" and res["threshold"] == 2.5 and res["seeds"] == S
    s0, s1 = res["per_seed"]
    assert s0["snapshot_paths"] == ["none", "left", "right"]
    assert s1["snapshot_paths"] == ["none", "none", "left"]
    assert s0["distinct_paths"] == 2 and s1["distinct_paths"] == 1
    assert s0["unique_consecutive"] == 3 and s1["unique_consecutive"] == 2
    assert s0["unique_vs_all"] == 3 and s1["unique_vs_all"] == 1
    assert s1["unique_vs_all_mask"] == [False, False, True]
    # snapshots 0 and 1 of seed 1 coincide: against the later ones only 0 is not unique
    assert s0["unique_vs_later"] == 3 and s1["unique_vs_later_mask"] == [False, True, True]
    assert s0["first_success_train"] == 2 and s1["first_success_train"] is None
    assert s0["first_success_eval"] == 3 and s1["first_success_eval"] == 5
    assert s0["eval_return_final"] == 5.0 and s1["eval_return_best"] == 15.0
    assert s0["snapshot_eval_return"] == [1.0, 3.0, 5.0]
    assert s0["success_rate"] == pytest.approx(2 / 6)
    d = np.asarray(s0["frechet"])
    assert d.shape == (3, 3) and np.allclose(d, d.T) and (d[~np.eye(3, dtype=bool)] > 2.5).all()
    np.testing.assert_allclose(s1["frechet"][0][1], 0.0, atol=1e-6)
    agg = res["aggregate"]
    assert agg["unique_consecutive_mean"] == 2.5 and agg["distinct_paths_mean"] == 1.5
    assert agg["unique_vs_later_mean"] == 2.5 and agg["unique_vs_all_mean"] == 2.0
    assert s0["policy_best_paths"] == ["left"] and s1["policy_best_paths"] == ["none"]
    assert agg["distinct_paths_best_mean"] == 0.5
    # the thesis's way: seed 0's final (5, right), best (3, left), fastest and last
    # goal-reaching (3 or 5, 5); seed 1's final, fastest and last are its one success (5, left)
    (m0,), (m1,) = s0["thesis_models"], s1["thesis_models"]
    assert m0["final"] == 5 and m0["best"] == 3 and m0["fastest"] in (3, 5) and m0["last"] == 5
    assert m1 == {"final": 5, "best": 1, "fastest": 5, "last": 5}
    assert s0["distinct_paths_thesis"] == 2 and s1["distinct_paths_thesis"] == 1
    assert s1["thesis_model_paths"] == ["left", "none", "left", "left"]
    assert agg["distinct_paths_thesis_mean"] == 1.5
    iv = agg["intervals"]["distinct_paths_thesis"]
    assert iv["mean"] == 1.5 and iv["low"] == 1.0 and iv["high"] == 2.0 and iv["n"] == 2
    assert agg["runs_solved_train"] == 1 and agg["runs_solved_eval"] == 2
    assert res["summary"] == {"steps_per_second": 1234.0, "compile_seconds": 5.0}
    for name in (
        "learning_curves.png",
        "trajectories.png",
        "final_positions.png",
        "frechet.png",
        "coupling.png",
    ):
        assert name in res["figures"]
        assert (out / name).stat().st_size > 1000, name


def test_eval_writes_into_run_dir_and_prints_table(tmp_path, capsys):
    run = write_run(tmp_path / "run")
    assert eval_cli.main([str(run), "--no-plots", "--threshold", "100"]) == 0
    text = capsys.readouterr().out
    assert "uniq consec/3" in text and "uniq later/3" in text and "1/1 (2 of 2)" in text
    res = json.loads((run / "eval.json").read_text())
    assert res["threshold"] == 100 and res["figures"] == []
    assert [r["unique_consecutive"] for r in res["per_seed"]] == [1, 1]
    assert [r["unique_vs_later"] for r in res["per_seed"]] == [1, 1]  # the last one alone


# a run of 2 policies x 4 iterations, 1 seed: the paths of each iteration's evaluation
POLICY_PLAN = ["left", "right", "left", "none", "none", "none", "none", "none"]


def write_policies_run(path: Path, best=(3, 5)) -> Path:
    cfg = config_lib.RunConfig.for_env(
        "maze",
        novelty="ae",
        seeds=1,
        policies=2,
        iterations=4,
        n_envs=N,
        n_steps=T,
        n_snapshots=2,
        out=str(path),
    )
    rundir.create(path)
    rundir.write_config(path, cfg)
    n_it = len(POLICY_PLAN)
    eval_xy = np.zeros((1, n_it, T, 2), np.float32)
    eval_len = np.zeros((1, n_it), np.int32)
    rows = []
    for it, name in enumerate(POLICY_PLAN):
        eval_xy[0, it], eval_len[0, it] = padded(name)
        rows.append(
            {
                "iteration": it,
                "seed": 0,
                "policy": it // 4,
                "eval_return": 1.0,
                "eval_success": float(name != "none"),
                "train_return": 0.0,
                "success_rate": 0.0,
                "ae_mu": 0.05,
                "ae_sigma": 0.02,
            }
        )
    rundir.append_metrics(path, rows)
    snap = np.asarray(config_lib.snapshot_iterations(cfg))
    pol = np.asarray([3, 7])
    rundir.write_trajectories(
        path,
        eval_xy=eval_xy,
        eval_len=eval_len,
        rollout_final_xy=np.zeros((1, n_it, N, 2), np.float32),
        snapshot_iterations=snap,
        snapshot_xy=eval_xy[:, snap],
        snapshot_len=eval_len[:, snap],
        policy_iterations=pol,
        policy_xy=eval_xy[:, pol],
        policy_len=eval_len[:, pol],
    )
    rundir.write_summary(path, summary_json([list(best)], [[1.0] * n_it]))
    return path


def test_thesis_way_counts_the_fastest_and_last_goal_reaching_models(tmp_path, capsys):
    """Policy 0 reaches the goal left (iterations 0, 2) and right (1); its final and best
    iterations (3) do not, nor does anything of policy 1: the final and best policies count no
    path, the thesis's models (fastest 0 and last 2, both left) one, all evaluations two."""
    run = write_policies_run(tmp_path / "run")
    assert eval_cli.main([str(run), "--no-plots"]) == 0
    text = capsys.readouterr().out
    assert "thesis" in text and "95% bootstrap interval" in text
    (r,) = json.loads((run / "eval.json").read_text())["per_seed"]
    assert r["thesis_models"] == [
        {"final": 3, "best": 3, "fastest": 0, "last": 2},
        {"final": 7, "best": 5, "fastest": None, "last": None},
    ]
    assert r["distinct_paths"] == 0 and r["distinct_paths_best"] == 0
    assert r["distinct_paths_thesis"] == 1 and r["distinct_paths_over_training"] == 2
    # the best iteration 1 (right) adds the other path
    run2 = write_policies_run(tmp_path / "run2", best=(1, 5))
    assert eval_cli.main([str(run2), "--no-plots"]) == 0
    (r2,) = json.loads((run2 / "eval.json").read_text())["per_seed"]
    assert r2["distinct_paths_best"] == 1 and r2["distinct_paths_thesis"] == 2


def test_missing_run_dir(tmp_path, capsys):
    assert eval_cli.main([str(tmp_path / "nope")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "does not exist" in err and len(err.splitlines()) == 1


def test_incomplete_run_dir(tmp_path, capsys):
    run = write_run(tmp_path / "unfinished", summary=False)
    assert eval_cli.main([str(run)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "summary.json" in err
    assert not (run / "eval.json").exists()


def test_gif_flag_wiring(tmp_path, monkeypatch, capsys):
    """--gif restores the final parameters, asks rollout.episode_qpos for each seed's qpos and
    renders it (the renderer itself is tested in test_plots.py)."""
    import types

    from nsjax import rollout
    from nsjax.analysis import plots

    run = write_run(tmp_path / "run")
    actor = {"params": {"w": np.arange(S * 3, dtype=np.float32).reshape(S, 3)}}
    rundir.save_params(run, "final", {"actor": actor, "critic": actor})
    fake_env = types.SimpleNamespace(mj_model=types.SimpleNamespace(nq=2), action_size=2)
    monkeypatch.setattr(policy_lib, "run_env", lambda cfg: fake_env)
    seen = []

    def fake_qpos(env, nets, params, key):
        seen.append(np.asarray(params.actor["params"]["w"]))
        return np.zeros((7, 2))

    def fake_render(mj_model, qpos, path, **kw):
        Path(path).write_bytes(b"GIF89a")
        return Path(path)

    monkeypatch.setattr(rollout, "episode_qpos", fake_qpos)
    monkeypatch.setattr(plots, "render_gif", fake_render)
    assert eval_cli.main([str(run), "--no-plots", "--gif"]) == 0
    np.testing.assert_array_equal(seen, [[0, 1, 2], [3, 4, 5]])
    res = json.loads((run / "eval.json").read_text())
    assert res["figures"] == ["final_seed0.gif", "final_seed1.gif"]

    def no_gl(*a, **kw):
        raise plots.RenderError("MuJoCo cannot render (MUJOCO_GL=unset: ...); set MUJOCO_GL=egl")

    monkeypatch.setattr(plots, "render_gif", no_gl)
    capsys.readouterr()
    assert eval_cli.main([str(run), "--no-plots", "--gif"]) == 3
    assert capsys.readouterr().err.startswith("error: MuJoCo cannot render")
