"""``entropy DIR/<name>``: the mean per-token entropy of every finished MA2DBT-family run's final policy.

A policy that collapses to near-deterministic choices without the return to show for it is the symptom of an
advantage that pushes the same options in every state (``docs/results/fig8_baselines_toys.md``). Each run's
``model.zip`` plays ``steps`` decisions of its env with sampled actions (masks on where the env has them),
from reset seed ``ENTROPY_SEED + training seed`` (disjoint from the training, evaluation and validation
seeds), and the teacher-forced pass of the policy gives the entropy of every token of every decision
(nats): ``H = −Σ_o π(o) log π(o)`` over the token's allowed options.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th

from sb3_ma2dbt.experiments.runner import RESULT
from sb3_ma2dbt.experiments.spec import SpecError

__all__ = ["ENTROPY_SEED", "entropy_table", "policy_entropy", "run_entropies"]

#: Reset seeds of the entropy episodes: this plus the run's training seed.
ENTROPY_SEED = 5_000_000


def policy_entropy(model: Any, env: gym.Env, steps: int, seed: int) -> float:
    """Mean per-token entropy of ``model``'s policy on ``steps`` decisions of its own sampled play.

    :param model: an MA2DBT-family model (its policy's ``evaluate_actions`` gives per-token entropies)
    :param env: the run's team-view env
    :param steps: decisions to play (episodes restart as they end)
    :param seed: the first reset's seed; torch's generator is seeded with it too
    :return: the mean over decisions and tokens, in nats
    """
    th.manual_seed(seed)
    obs, _ = env.reset(seed=seed)
    base = env.unwrapped
    entropies = []
    for _ in range(steps):
        masks = base.action_masks() if hasattr(base, "action_masks") else None
        action, _ = model.predict(obs, deterministic=False, action_masks=masks)
        batch_obs = th.as_tensor(np.asarray(obs), dtype=th.float32).unsqueeze(0)
        batch_masks = None if masks is None else th.as_tensor(np.asarray(masks)).unsqueeze(0)
        with th.no_grad():
            _, _, entropy = model.policy.evaluate_actions(batch_obs, th.as_tensor(action).unsqueeze(0), batch_masks)
        entropies.append(float(entropy.mean()))
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            obs, _ = env.reset()
    return float(np.mean(entropies))


def run_entropies(root: str | Path, steps: int = 200) -> list[dict[str, Any]]:
    """:func:`policy_entropy` of every finished run under ``root`` whose model is of the MA2DBT family.

    :param root: ``DIR/<name>``
    :param steps: decisions per run
    :return: one ``{"algo", "env", "seed", "entropy"}`` per run, sorted
    """
    from sb3_ma2dbt.evaluate import load_model
    from sb3_ma2dbt.ma2dbt import MA2DBT
    from sb3_ma2dbt.zoo import register

    if steps < 1:
        raise SpecError(f"--steps must be ≥ 1, got {steps}")
    register()
    root = Path(root)
    rows = []
    for result_path in sorted(root.glob(f"*/*/seed_*/{RESULT}")):
        result = json.loads(result_path.read_text())
        _, model = load_model(result_path.parent / result["files"]["model"])
        if not isinstance(model, MA2DBT):
            continue
        env = gym.make(result["env_id"], **result["env_kwargs"])
        try:
            value = policy_entropy(model, env, steps, ENTROPY_SEED + int(result["seed"]))
        finally:
            env.close()
        rows.append({"algo": result["algo"], "env": result["env"], "seed": int(result["seed"]), "entropy": value})
    if not rows:
        raise SpecError(f"{root}: no finished MA2DBT-family run (<algo>/<env>/seed_<n>/{RESULT} with its model.zip)")
    return rows


def entropy_table(rows: list[dict[str, Any]], steps: int) -> str:
    """The rows as a Markdown table: one line per algorithm label, one column per env, the seeds' values.

    :param rows: :func:`run_entropies`'s rows
    :param steps: decisions per run (for the caption)
    :return: the Markdown
    """
    algos = list(dict.fromkeys(row["algo"] for row in rows))
    env_names = list(dict.fromkeys(row["env"] for row in rows))
    lines = [
        f"Mean per-token entropy (nats) of each run's final policy on {steps} decisions of its own sampled play "
        f"(reset seed {ENTROPY_SEED:,} + training seed), seeds in order.",
        "",
        "| algo | " + " | ".join(env_names) + " |",
        "|---|" + "---|" * len(env_names),
    ]
    by_seed = sorted(rows, key=lambda r: r["seed"])
    for algo in algos:
        cells = []
        for env_name in env_names:
            values = [f"{r['entropy']:.2f}" for r in by_seed if (r["algo"], r["env"]) == (algo, env_name)]
            cells.append(", ".join(values) or "–")
        lines.append(f"| {algo} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
