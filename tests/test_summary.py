"""summary.json's typed schema (nsjax.driver.summary): JSON round trip key for key, and the merge of
a --procs sweep."""

import json

from nsjax.driver.summary import PolicyInfo, Summary


def _part(first_seed_value, run_s, n_seeds=2):
    seeds = [
        {
            "seed": s,
            "final_eval_return": 1.0 + s + first_seed_value,
            "final_eval_success": 0.0,
            "best_eval_return": 2.0,
            "best_iteration": 3,
            "best_eval_success": 1.0,
            "first_success_iteration": None,
            "first_eval_success_iteration": 4,
            "policy_eval_return": [1.0, 2.0],
            "policy_best_eval_return": [1.5, 2.5],
            "policy_best_iteration": [3, 7],
            "policy_fastest_goal_iteration": [-1, 5],
            "policy_last_goal_iteration": [-1, 7],
        }
        for s in range(n_seeds)
    ]
    return {
        "env": "open-maze",
        "novelty": "ae",
        "seeds": seeds,
        "iterations": 4,
        "policies": 2,
        "policy_info": [
            {
                "policy": 0,
                "last_iteration": 3,
                "archive_seconds": run_s / 10,
                "ae_loss_first": [0.5 + first_seed_value] * n_seeds,
                "ae_loss_last": [0.1] * n_seeds,
                "ae_windows_valid": [8] * n_seeds,
            },
            {"policy": 1, "last_iteration": 7},
        ],
        "env_steps": 100,
        "steps_per_second": 100 / run_s,
        "run_seconds": run_s,
        "compile_seconds": 5.0 + run_s,
        "has_success": False,
        "device": "TFRT_CPU_0",
        "devices": 1,
    }


def test_round_trip_is_the_same_json():
    d = _part(0, 10.0)
    back = Summary.from_json(d).to_json()
    assert json.dumps(back) == json.dumps(d)  # key for key, in order
    info = Summary.from_json(d).policy_info[0]
    assert info.seconds == {"archive_seconds": 1.0} and set(info.per_seed) == {
        "ae_loss_first",
        "ae_loss_last",
        "ae_windows_valid",
    }
    assert PolicyInfo.from_json({"policy": 1, "last_iteration": 7}).to_json() == {
        "policy": 1,
        "last_iteration": 7,
    }


def test_merge_of_a_sweep():
    a, b = Summary.from_json(_part(0, 10.0)), Summary.from_json(_part(100, 20.0, n_seeds=1))
    m = Summary.merge([a, b], [0, 2]).to_json()
    assert [s["seed"] for s in m["seeds"]] == [0, 1, 2]
    assert m["seeds"][2]["final_eval_return"] == 101.0
    assert m["policy_info"][0]["ae_loss_first"] == [0.5, 0.5, 100.5]
    assert m["policy_info"][0]["archive_seconds"] == 2.0  # the slowest process's
    assert m["env_steps"] == 200 and m["run_seconds"] == 20.0 and m["compile_seconds"] == 25.0
    assert m["steps_per_second"] == 10.0 and m["procs"] == 2
    assert list(m)[-1] == "procs" and m["policy_info"][1] == {"policy": 1, "last_iteration": 7}
