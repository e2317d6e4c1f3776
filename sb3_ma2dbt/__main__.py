"""``python -m sb3_ma2dbt``: train MA2DBT on a registered env with a progress bar, then evaluate it.

The default env is ``EscortEnv-v0`` (the paper's escort mission) when it is installed; otherwise the best
available of ``GoTogether-v0`` and ``CoordinationGame-v0``. Prints the trained policy's return against a
uniformly random policy over the same evaluation seeds.
"""

from __future__ import annotations

import argparse
import importlib
import time

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.env_util import make_vec_env

import envs
from sb3_ma2dbt import MA2DBT

PREFERRED_ENVS = ("EscortEnv-v0", "GoTogether-v0", "CoordinationGame-v0")


def available_env() -> str:
    """The first env of :data:`PREFERRED_ENVS` whose module imports and builds."""
    for env_id in PREFERRED_ENVS:
        try:
            importlib.import_module(envs.ENV_MODULES[env_id])
            gym.make(env_id).close()
        except (ImportError, AttributeError):
            continue
        return env_id
    raise RuntimeError(f"None of {PREFERRED_ENVS} can be built.")


def evaluate(env_id: str, policy, episodes: int, seed: int) -> np.ndarray:
    """Episode returns of ``policy(env, obs) -> action`` over seeds ``seed, seed + 1, ...``.

    :param env_id: the gymnasium id
    :param policy: callable ``(env, obs) -> action``
    :param episodes: number of episodes
    :param seed: first evaluation seed
    :return: the returns
    """
    env = gym.make(env_id)
    returns = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        env.action_space.seed(seed + episode)
        total, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(policy(env, obs))
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    env.close()
    return np.asarray(returns)


class _HelpFormatter(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
    """The module docstring as written, and every option's default in ``--help``."""


def main(argv: list[str] | None = None) -> None:
    """Parse the arguments, train, evaluate and print the result.

    :param argv: command-line arguments (None: ``sys.argv``)
    """
    parser = argparse.ArgumentParser(prog="python -m sb3_ma2dbt", description=__doc__, formatter_class=_HelpFormatter)
    parser.add_argument("--env", default=None, help="registered env id; unset: the best available")
    parser.add_argument("--timesteps", type=int, default=20_000, help="training budget in team-steps")
    parser.add_argument("--n-envs", type=int, default=4, help="parallel envs (DummyVecEnv)")
    parser.add_argument("--seed", type=int, default=0, help="training seed")
    parser.add_argument("--eval-episodes", type=int, default=10, help="evaluation episodes (seeds 10_000, ...)")
    parser.add_argument("--save", default=None, help="save the trained model to this zip")
    parser.add_argument(
        "--num-threads",
        type=int,
        default=1,
        help="torch threads (0 or less: torch's default, one per core); one thread keeps a busy machine from "
        "slowing training many times over (docs/results/threads.md)",
    )
    args = parser.parse_args(argv)
    if args.num_threads > 0:
        th.set_num_threads(args.num_threads)
    env_id = args.env or available_env()
    if env_id not in gym.registry:
        parser.error(f"unknown env id {env_id!r}; registered by this package: {sorted(envs.ENV_MODULES)}")
    print(
        f"Training MA2DBT on {env_id} for {args.timesteps} team-steps "
        f"({args.n_envs} envs, seed {args.seed}, {th.get_num_threads()} torch threads)"
    )
    venv = make_vec_env(env_id, n_envs=args.n_envs, seed=args.seed)
    model = MA2DBT("MlpPolicy", venv, seed=args.seed, n_steps=max(1, 256 // args.n_envs), batch_size=256)
    start = time.perf_counter()
    model.learn(args.timesteps, progress_bar=True)
    elapsed = time.perf_counter() - start
    if args.save:
        model.save(args.save)
    trained = evaluate(
        env_id,
        lambda env, obs: model.predict(obs, deterministic=True, action_masks=env.unwrapped.action_masks())[0],
        args.eval_episodes,
        10_000,
    )
    random = evaluate(env_id, lambda env, obs: env.action_space.sample(), args.eval_episodes, 10_000)
    print(f"trained in {elapsed:.0f} s ({args.timesteps / elapsed:.0f} team-steps/s)")
    print(f"MA2DBT (deterministic): return {trained.mean():.3f} ± {trained.std():.3f} over {args.eval_episodes} episodes")
    print(f"random policy:          return {random.mean():.3f} ± {random.std():.3f}")


if __name__ == "__main__":
    main()
