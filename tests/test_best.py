"""The best-policy record carried in the training state (nsjax.trainer.BestPolicy)."""

import jax.numpy as jnp
import numpy as np

from nsjax.trainer import no_best, update_best


def test_best_changes_only_when_the_return_improves():
    returns = [1.0, 3.0, 2.0, 3.0, 5.0, -1.0, 5.0]
    best = no_best({"w": jnp.float32(-1.0)})
    seen = []
    for it, r in enumerate(returns):
        actor = {"w": jnp.float32(it)}  # the actor evaluated at iteration it
        best = update_best(best, actor, jnp.float32(r), it)
        seen.append((int(best.iteration), float(best.eval_return), float(best.actor["w"])))
    assert seen == [(0, 1, 0), (1, 3, 1), (1, 3, 1), (1, 3, 1), (4, 5, 4), (4, 5, 4), (4, 5, 4)]


def test_a_nan_return_never_becomes_best():
    best = update_best(no_best({"w": jnp.zeros(2)}), {"w": jnp.ones(2)}, jnp.float32(2.0), 0)
    best = update_best(best, {"w": jnp.full(2, 7.0)}, jnp.float32(jnp.nan), 1)
    assert int(best.iteration) == 0 and np.all(np.asarray(best.actor["w"]) == 1.0)
