"""nsjax against the thesis's own stack, side by side in one process: the speed ratio.

The thesis (sections 6 and 7) trained with Stable-Baselines3 PPO on Gymnasium envs, a PyTorch
linear autoencoder scoring every step (between-policy novelty, section 6) and a PyTorch LSTM-AE
in a rollout-end callback (on-policy novelty, section 7). This script rebuilds that stack with
the same hyperparameters and times it against ``nsjax.trainer.make_train`` on the same envs:

* SB3 PPO: 8 envs (``DummyVecEnv``), n_steps 1024, minibatch 32, 3 epochs, lr 3e-4, gamma 0.99,
  GAE 0.95, clip 0.2, separate [64, 64] tanh policy and value nets, and after every rollout a
  callback that runs 8 deterministic evaluation episodes (``evaluate_policy`` on 8 envs, one
  episode each). Envs: Gymnasium-Robotics PointMaze on ``envs.maze.DECEPTIVE_MAP`` (no position
  noise, 1024 steps, observation [x, y, vx, vy], reward 1 - d/5 and the 2500 goal bonus, as
  ``envs/maze.py``), Gymnasium ``Swimmer-v5`` (1024 steps), Gymnasium ``BipedalWalker-v3``
  (``walker``: n_steps and episodes of 1536 steps, thesis Table 10) and the PyBullet UR5 reach
  task (``ur5``: ``envs.ur5.UR5Reach``, the Gymnasium env that nsjax's ``ur5`` steps, in a
  512-step ``TimeLimit``; n_steps 512, Table 10). nsjax steps the walker and the UR5 through
  the host-callback adapter in its own process (``envs/host.py``), its 8 identical UR5
  evaluation episodes once (``repeat_first``: the UR5's reset is the fixed neutral pose), where
  SB3's ``evaluate_policy`` steps all 8.
* ``ae`` (K = 1 and 5 AEs, ``ae1``/``ae5``): a vec-env wrapper keeps each env's last 32 states;
  every step, each full window (32 x obs_dim, no normalisation) goes through the K linear AEs
  (encoder 512-256-128-64-32, decoder back, ReLU), the lowest MSE is squashed with the running
  mean and std, and mixed 50/50 into the reward. The AEs are untrained: training them between
  policies is not part of a training step.
* ``lstm``: at the end of every rollout a callback reconstructs each env's 1024-step sequence
  with the LSTM-AE (encoder LSTM hidden 8, decoder LSTM hidden 16 + linear), writes
  r/2 + eps (2 e_t / max e - 1)/2 into the rollout buffer, recomputes GAE from it (without
  that the rewrite changes nothing), then trains the AE env by env, up to 10 Adam steps
  (lr 1e-3, clip 1.0) each, stopping below a loss of 1e-3.
* nsjax: ``jax.jit(jax.vmap(make_train(...).run_chunk))`` as train.py compiles it, for 1 and N
  seeds, every novelty mode (``aeK``: an archive holding K AEs); compile apart.

Steps per second = training env steps / wall time (evaluation episodes not counted on either
side; they are in the wall time of both). The timed rounds alternate SB3 and nsjax (one SB3
rollout+update, then one nsjax call of each seed count, ``--rounds`` times, median kept), so
both sides see the same load on a shared machine. SB3 trains one seed per process: N seeds of
it take N times as long, so the N-seed ratio is nsjax's summed steps/s over SB3's one-seed
figure.

    pip install -e '.[compare]'
    python benchmarks/compare_sb3.py --envs maze swimmer --novelty none ae1 ae5 lstm --seeds 1 5
    python benchmarks/compare_sb3.py --envs walker --novelty none --seeds 1 --rounds 1
    python benchmarks/compare_sb3.py --envs ur5 --novelty none --seeds 1 --rounds 2
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

N_ENVS, WINDOW = 8, 32
#: Table 10: steps per env = episode
N_STEPS = {"maze": 1024, "swimmer": 1024, "walker": 1536, "ur5": 512}
MAZE_DISTANCE_SCALE, MAZE_BONUS = 5.0, 2500.0


# -- the thesis's stack ------------------------------------------------------------------------


def make_gym_env(name: str):
    """One Gymnasium env as the thesis's stack sees it (episodes of ``N_STEPS[name]`` steps)."""
    import gymnasium as gym

    if name == "swimmer":
        return gym.make("Swimmer-v5", max_episode_steps=N_STEPS[name])
    if name == "walker":
        return gym.make("BipedalWalker-v3", max_episode_steps=N_STEPS[name])
    if name == "ur5":
        from envs.ur5 import UR5Reach

        return gym.wrappers.TimeLimit(UR5Reach(), max_episode_steps=N_STEPS[name])
    if name != "maze":
        raise SystemExit(
            f"error: --envs {name}: the comparison covers maze, swimmer, walker and ur5"
        )
    import gymnasium_robotics

    from envs.maze import DECEPTIVE_MAP

    gym.register_envs(gymnasium_robotics)
    env = gym.make(
        "PointMaze_UMaze-v3",
        maze_map=DECEPTIVE_MAP,
        continuing_task=False,
        max_episode_steps=N_STEPS[name],
    )
    env.unwrapped.position_noise_range = 0.0  # start and goal exactly on their cells

    class DeceptiveReward(gym.Wrapper):
        """Observation [x, y, vx, vy]; reward 1 - d/5, +2500 on reaching the goal."""

        def __init__(self, env):
            super().__init__(env)
            self.observation_space = env.observation_space["observation"]

        def reset(self, **kw):
            obs, info = self.env.reset(**kw)
            return obs["observation"], info

        def step(self, action):
            obs, _, terminated, truncated, info = self.env.step(action)
            d = float(((obs["achieved_goal"] - obs["desired_goal"]) ** 2).sum() ** 0.5)
            reward = 1.0 - d / MAZE_DISTANCE_SCALE + (MAZE_BONUS if terminated else 0.0)
            return obs["observation"], reward, terminated, truncated, info

    return DeceptiveReward(env)


def linear_ae(in_dim: int):
    """The thesis's linear AE: in - 512-256-128-64-32 - 64-128-256-512 - in, ReLU between."""
    from torch import nn

    sizes = [in_dim, 512, 256, 128, 64, 32, 64, 128, 256, 512, in_dim]
    layers: list = []
    for a, b in zip(sizes[:-1], sizes[1:], strict=True):
        layers += [nn.Linear(a, b), nn.ReLU()]
    return nn.Sequential(*layers[:-1])


def ae_scoring_wrapper(venv, n_aes: int):
    """A VecEnv wrapper scoring every step with the lowest MSE over ``n_aes`` linear AEs."""
    import numpy as np
    import torch
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class AEScore(VecEnvWrapper):
        def __init__(self, venv):
            super().__init__(venv)
            self.obs_dim = venv.observation_space.shape[0]
            self.aes = [linear_ae(WINDOW * self.obs_dim) for _ in range(n_aes)]
            self.window = np.zeros((venv.num_envs, WINDOW, self.obs_dim), np.float32)
            self.filled = np.zeros(venv.num_envs, int)
            self.seen = np.zeros(3)  # count, sum and sum of squares of the scored MSEs
            self.alpha = 0.5

        def reset(self):
            obs = self.venv.reset()
            self.filled[:] = 0
            self._push(obs)
            return obs

        def _push(self, obs):
            self.window = np.roll(self.window, -1, axis=1)
            self.window[:, -1] = obs
            self.filled = np.minimum(self.filled + 1, WINDOW)

        def step_wait(self):
            obs, reward, done, infos = self.venv.step_wait()
            # the window of the state just reached: the pre-reset terminal obs when done
            last = np.array(
                [
                    i["terminal_observation"] if d else o
                    for o, d, i in zip(obs, done, infos, strict=True)
                ]
            )
            self._push(last)
            with torch.no_grad():
                x = torch.from_numpy(self.window.reshape(self.num_envs, -1))
                mse = torch.stack([((ae(x) - x) ** 2).mean(-1) for ae in self.aes]).min(0).values
            mse = mse.numpy()
            full = self.filled == WINDOW
            self.seen += [full.sum(), mse[full].sum(), (mse[full] ** 2).sum()]
            n, total, sq = self.seen
            mu, sigma = (total / n, np.sqrt(max(sq / n - (total / n) ** 2, 0))) if n else (0, 1)
            score = np.where(full, 2 / (1 + np.exp(-(mse - mu) / (sigma + 1e-8))) - 1, 0.0)
            reward = (1 - self.alpha) * reward + self.alpha * score
            self.filled[done] = 0  # a window never spans two episodes
            self.window[done] = 0
            self._push_reset(obs, done)
            return obs, reward.astype(np.float32), done, infos

        def _push_reset(self, obs, done):
            if done.any():
                self.window[done, -1] = obs[done]
                self.filled[done] = 1

    return AEScore(venv)


def lstm_ae(obs_dim: int, enc_hidden: int = 8, dec_hidden: int = 16):
    import torch
    from torch import nn

    class LSTMAE(nn.Module):
        def __init__(self):
            super().__init__()
            self.enc = nn.LSTM(obs_dim, enc_hidden, batch_first=True)
            self.dec = nn.LSTM(enc_hidden, dec_hidden, batch_first=True)
            self.out = nn.Linear(dec_hidden, obs_dim)

        def forward(self, x):  # [B, T, obs_dim]
            h, _ = self.enc(x)
            code = h[:, -1:].expand(-1, x.shape[1], -1)
            d, _ = self.dec(code)
            return self.out(d)

    return LSTMAE().to(torch.float32)


def sb3_callbacks(eval_venv, novelty: str, obs_dim: int):
    """The rollout-end callbacks: LSTM-AE scoring and training (``lstm``), then evaluation."""
    import numpy as np
    import torch
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.evaluation import evaluate_policy

    class Evaluate(BaseCallback):
        def _on_step(self):
            return True

        def _on_rollout_end(self):
            evaluate_policy(self.model, eval_venv, n_eval_episodes=N_ENVS, deterministic=True)

    class LSTMNovelty(BaseCallback):
        def __init__(self):
            super().__init__()
            self.ae = lstm_ae(obs_dim)
            self.opt = torch.optim.Adam(self.ae.parameters(), lr=1e-3)
            self.iteration = 0

        def _on_step(self):
            return True

        def _on_rollout_end(self):
            buf = self.model.rollout_buffer
            seq = torch.from_numpy(np.swapaxes(buf.observations, 0, 1).astype(np.float32))
            with torch.no_grad():
                err = (self.ae(seq) - seq).abs().mean(-1).T.numpy()  # [T, N]
            score = 2 * err / err.max() - 1
            eps = float(np.exp(-0.01 * self.iteration))
            buf.rewards[:] = 0.5 * buf.rewards + 0.5 * eps * score
            buf.compute_returns_and_advantage(self.locals["values"], self.locals["dones"])
            for e in range(seq.shape[0]):
                x = seq[e : e + 1]
                for _ in range(10):
                    loss = ((self.ae(x) - x) ** 2).mean()
                    if loss.item() < 1e-3:
                        break
                    self.opt.zero_grad()
                    loss.backward()
                    torch.nn.utils.clip_grad_norm_(self.ae.parameters(), 1.0)
                    self.opt.step()
            self.iteration += 1

    cbs = [LSTMNovelty()] if novelty == "lstm" else []
    return cbs + [Evaluate()]


class SB3Run:
    """One SB3 PPO learner, advanced one rollout + update at a time."""

    def __init__(self, env_name: str, novelty: str, seed: int = 0):
        import torch
        from stable_baselines3 import PPO
        from stable_baselines3.common.callbacks import CallbackList
        from stable_baselines3.common.env_util import make_vec_env

        venv = make_vec_env(lambda: make_gym_env(env_name), n_envs=N_ENVS, seed=seed)
        if novelty.startswith("ae"):
            venv = ae_scoring_wrapper(venv, int(novelty[2:]))
        eval_venv = make_vec_env(lambda: make_gym_env(env_name), n_envs=N_ENVS, seed=seed + 1)
        self.n_steps = N_STEPS[env_name]
        self.model = PPO(
            "MlpPolicy",
            venv,
            n_steps=self.n_steps,
            batch_size=32,
            n_epochs=3,
            learning_rate=3e-4,
            gamma=0.99,
            gae_lambda=0.95,
            clip_range=0.2,
            policy_kwargs={
                "net_arch": {"pi": [64, 64], "vf": [64, 64]},
                "activation_fn": torch.nn.Tanh,
            },
            device="cpu",
            seed=seed,
            verbose=0,
        )
        obs_dim = venv.observation_space.shape[0]
        self.callback = CallbackList(sb3_callbacks(eval_venv, novelty, obs_dim))

    def rollout(self) -> float:
        """One rollout (8 x n_steps), its callbacks and the PPO update; wall seconds."""
        t = time.perf_counter()
        self.model.learn(N_ENVS * self.n_steps, callback=self.callback, reset_num_timesteps=False)
        return time.perf_counter() - t


# -- nsjax -------------------------------------------------------------------------------------


class NSJaxRun:
    """``run_chunk`` jitted and vmapped over seeds as train.py does; compiled on creation."""

    def __init__(self, env_name: str, novelty: str, seeds: int, iterations: int, n_aes: int = 0):
        import jax
        import jax.numpy as jnp

        import envs
        from nsjax.config import RunConfig, episode_length
        from nsjax.trainer import make_train, seed_keys

        policies = n_aes + 1 if novelty == "ae" else 1
        cfg = RunConfig.for_env(
            env_name, novelty=novelty, seeds=seeds, iterations=iterations, policies=policies
        )
        env = envs.make(env_name, episode_length=episode_length(cfg))
        trainer = make_train(cfg, env)
        init_keys, self.keys = seed_keys(cfg.seed, seeds)
        self.state = jax.jit(jax.vmap(trainer.init))(init_keys)
        if novelty == "ae":  # n_aes filled slots: random AEs cost what trained ones do
            ae = self.state.novelty["ae"].replace(count=jnp.full((seeds,), n_aes, jnp.int32))
            self.state = self.state.replace(novelty={"ae": ae})
        fn = jax.jit(jax.vmap(trainer.run_chunk, in_axes=(0, 0, None)), static_argnums=2)
        t = time.perf_counter()
        self.compiled = fn.lower(self.state, self.keys, iterations).compile()
        self.compile_s = time.perf_counter() - t
        self.steps = seeds * iterations * cfg.n_envs * cfg.n_steps

    def call(self) -> float:
        import jax

        t = time.perf_counter()
        self.state, info = self.compiled(self.state, self.keys)
        jax.block_until_ready(info)
        return time.perf_counter() - t


# -- the comparison ----------------------------------------------------------------------------


def nsjax_mode(novelty: str) -> str | None:
    """The nsjax mode timed against an SB3 variant, or None where nsjax has none yet."""
    from nsjax.novelty.modes import names

    mode = "ae" if novelty.startswith("ae") else novelty
    return mode if mode in names() else None


def compare(env_name, novelty, seeds, rounds, iterations, log) -> list[dict]:
    mode = nsjax_mode(novelty)
    sb3 = SB3Run(env_name, novelty)
    ours = {}
    if mode is not None:
        for s in seeds:
            n_aes = int(novelty[2:]) if mode == "ae" else 0
            ours[s] = NSJaxRun(env_name, mode, s, iterations, n_aes)
            log(f"  nsjax {env_name}/{mode} x{s}: compiled in {ours[s].compile_s:.1f} s")
    sb3.rollout()  # warm-up: torch's first calls, env construction
    for r in ours.values():
        r.call()
    sb3_t, our_t = [], {s: [] for s in ours}
    for _ in range(rounds):  # interleaved: both sides see the same load
        sb3_t.append(sb3.rollout())
        for s, r in ours.items():
            our_t[s].append(r.call())
    sb3_sps = N_ENVS * sb3.n_steps / statistics.median(sb3_t)
    rows = []
    for s in seeds:
        row = {"env": env_name, "novelty": novelty, "seeds": s, "sb3_sps": sb3_sps}
        if s in ours:
            row["nsjax_mode"] = mode
            row["nsjax_sps"] = ours[s].steps / statistics.median(our_t[s])
            row["compile_s"] = ours[s].compile_s
            row["ratio"] = row["nsjax_sps"] / sb3_sps
        rows.append(row)
        log(format_row(row))
    return rows


HEADER = (
    f"{'env':>8} {'novelty':>8} {'seeds':>5} {'SB3 steps/s':>12} {'nsjax steps/s':>14} "
    f"{'ratio':>7} {'compile s':>10}"
)


def format_row(r: dict) -> str:
    ours = f"{r['nsjax_sps']:>14,.0f}" if "nsjax_sps" in r else f"{'-':>14}"
    ratio = f"{r['ratio']:>6.1f}x" if "ratio" in r else f"{'-':>7}"
    comp = f"{r['compile_s']:>10.1f}" if "compile_s" in r else f"{'-':>10}"
    head = f"{r['env']:>8} {r['novelty']:>8} {r['seeds']:>5} {r['sb3_sps']:>12,.0f}"
    return f"{head} {ours} {ratio} {comp}"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--envs", nargs="+", default=["maze", "swimmer"])
    p.add_argument(
        "--novelty",
        nargs="+",
        default=["none", "ae1", "ae5", "lstm"],
        help="none, ae<K> (K linear AEs scoring every step, SB3 side only), lstm",
    )
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 5], help="nsjax seed counts")
    p.add_argument("--rounds", type=int, default=2, help="timed rounds (median kept)")
    p.add_argument("--iterations", type=int, default=2, help="nsjax iterations per timed call")
    p.add_argument(
        "--torch-threads",
        type=int,
        default=1,
        help="torch intra-op threads (default 1: faster for these small nets)",
    )
    a = p.parse_args(argv)
    try:
        import jax
        import stable_baselines3
        import torch
    except ImportError as e:
        print(f"error: {e.name} is missing; pip install -e '.[compare]'", file=sys.stderr)
        return 2
    torch.set_num_threads(a.torch_threads)

    def log(line: str) -> None:
        print(line, flush=True)

    log(
        f"jax {jax.__version__} ({jax.devices()[0].platform}), torch {torch.__version__} "
        f"({a.torch_threads} thread(s)), stable-baselines3 {stable_baselines3.__version__}, "
        f"{os.cpu_count()} cpus, load average {os.getloadavg()[0]:.1f}"
    )
    rows = []
    for env_name in a.envs:
        for nov in a.novelty:
            log(f"{env_name} / {nov} ...")
            rows += compare(env_name, nov, a.seeds, a.rounds, a.iterations, log)
    log(f"load average at the end {os.getloadavg()[0]:.1f}")
    log(HEADER)
    for r in rows:
        log(format_row(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
