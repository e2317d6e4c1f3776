"""``python -m sb3_ma2dbt.benchmarks.clone_agreement``: where a clone of the escort's scripted policy departs from it.

A diagnosis for the warm start (issue 14, item 8; beyond the paper). MA2DBT clones the scripted policy's
decisions on training-side seeds (:func:`sb3_ma2dbt.ma2dbt.behaviour_cloning.behaviour_clone`, the same
setting as ``escort_learning --warm-start``), then two kinds of episodes are played on held-out evaluation
seeds (``1_000_000 + j``):

* **the teacher's states**: the scripted policy plays;
* **the clone's states**: the clone plays (sampling, as PPO would start from it).

In every state the scripted policy says what it would do (it sees every observation in order, so its memory
follows the episode: :func:`~sb3_ma2dbt.ma2dbt.behaviour_cloning.collect_corrections`), and the clone's most
likely composite action (``predict(..., deterministic=True)`` with the masks) is compared with it, per
sub-action and for the whole action of each live UAV, overall and per phase of the scripted policy (``scout``,
``gather``, ``ingress``: :class:`envs.escort.ScriptedPolicy`). Writes a page (default
``docs/results/clone_agreement.md``) and its JSON.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from sb3_ma2dbt.benchmarks.escort_learning import EVAL_SEED
from sb3_ma2dbt.common.evaluation import ScriptedActor


def sub_action_names(has_recon: bool, has_jam: bool, variant: str) -> list[str]:
    """The names of a UAV's sub-actions on an escort level (``docs/escort_env.md``, "Agents' actions").

    :param has_recon: the level scans (recon, full)
    :param has_jam: the level jams (jam3, jam6, full)
    :param variant: ``"paper"`` or ``"reduced"``
    :return: the names, in the action's order
    """
    names = ["flight", "speed"] + (["scan"] if has_recon else [])
    if has_jam:
        names += ["jam target", "jam intensity", "jam band"] if variant == "paper" else ["jam"]
    return names


class PhaseTeacher(ScriptedActor):
    """The scripted policy, noting its phase at every decision (after deciding)."""

    def __init__(self) -> None:
        super().__init__()
        self.phases: list[str] = []

    def __call__(self, obs: np.ndarray, env: Any) -> np.ndarray:
        """The scripted joint action; its phase is appended to :attr:`phases`.

        :param obs: the team observation
        :param env: the team view
        :return: the flat joint action
        """
        action = super().__call__(obs, env)
        self.phases.append(str(self.policy.phase))
        return action


def agreement(
    predicted: np.ndarray, labels: np.ndarray, alive: np.ndarray, phases: np.ndarray, names: Sequence[str]
) -> dict[str, dict[str, float]]:
    """Share of live UAVs' sub-actions (and whole actions) where the prediction is the label, per phase.

    :param predicted: ``(N, n_agents * d)`` the clone's actions
    :param labels: ``(N, n_agents * d)`` the teacher's
    :param alive: ``(N, n_agents)`` which UAVs live (a destroyed one's decisions are not counted)
    :param phases: ``(N,)`` the teacher's phase at each step
    :param names: the ``d`` sub-actions' names
    :return: ``"all"`` and each phase → ``share`` of the steps, ``steps``, one agreement per sub-action name and
        ``whole action``
    """
    d = len(names)
    n = labels.shape[1] // d
    same = predicted.reshape(-1, n, d) == labels.reshape(-1, n, d)  # (N, n, d)
    out = {}
    for phase in ["all", *sorted(set(phases.tolist()))]:
        rows = np.ones(len(phases), dtype=bool) if phase == "all" else phases == phase
        live = alive[rows]  # (M, n)
        row = {"share": float(rows.mean()), "steps": int(rows.sum())}
        for j, name in enumerate(names):
            row[name] = float(same[rows][..., j][live].mean()) if live.any() else float("nan")
        row["whole action"] = float(same[rows].all(-1)[live].mean()) if live.any() else float("nan")
        out[phase] = row
    return out


def measure(
    level: str, seed: int, demos: int, epochs: int, episodes: int, hyperparams: dict[str, Any], max_cycles: int
) -> dict[str, Any]:
    """Clone, then measure the agreement on the teacher's and on the clone's own held-out episodes.

    :param level: the escort level
    :param seed: the training seed (model and demonstration seeds ``seed · 1000 + 8 + j``)
    :param demos: scripted demonstration episodes
    :param epochs: cloning epochs
    :param episodes: held-out episodes of each kind
    :param hyperparams: MA2DBT arguments (as ``escort_learning --hyperparams``)
    :param max_cycles: episode length
    :return: the clone's fit, and per kind of episode its metrics and agreement
    """
    import gymnasium as gym
    import torch as th
    from stable_baselines3.common.vec_env import VecMonitor

    import envs  # noqa: F401  (registers the ids)
    from envs.escort import EscortVecEnv
    from sb3_ma2dbt import MA2DBT
    from sb3_ma2dbt.benchmarks.escort_learning import with_schedules
    from sb3_ma2dbt.common.evaluation import ModelActor
    from sb3_ma2dbt.ma2dbt.behaviour_cloning import behaviour_clone, collect_corrections, collect_demonstrations

    th.set_num_threads(1)
    n_envs = 8
    venv = VecMonitor(EscortVecEnv(n_envs, seed=seed * 1000, level=level, max_cycles=max_cycles))
    model = MA2DBT("MlpPolicy", venv, seed=seed, device="cpu", **with_schedules(hyperparams))
    env = gym.make("EscortEnv-v0", level=level, max_cycles=max_cycles)
    base = env.unwrapped.par_env
    names = sub_action_names(base.has_recon, base.has_jam, base.variant)
    assert len(names) == len(model.policy.nvec_agent)
    train_seeds = [seed * 1000 + n_envs + j for j in range(demos)]
    data, dropped = collect_demonstrations(env, ScriptedActor(), train_seeds, model.gamma).within_masks(
        model.policy.nvec_agent
    )
    fit = behaviour_clone(model, data, epochs=epochs, batch_size=model.batch_size, seed=seed)
    result: dict[str, Any] = {"clone": {**fit[-1], "team_steps": len(data.actions), "dropped_outside_masks": dropped}}
    eval_seeds = [EVAL_SEED + j for j in range(episodes)]
    for kind, beta in (("teacher's states", 1.0), ("clone's states", 0.0)):
        teacher = PhaseTeacher()
        played = collect_corrections(env, ModelActor(model, deterministic=False), teacher, eval_seeds, model.gamma, beta)
        phases = np.array(teacher.phases[1:])  # the first call is evaluate_actor's warm-up
        assert len(phases) == len(played.actions)
        predicted, _ = model.predict(played.observations, deterministic=True, action_masks=played.action_masks)
        alive = np.abs(played.observations).sum(-1) > 0  # a destroyed UAV's row is zero
        metrics = ("completion", "success", "located_radars", "uav_losses", "return")
        result[kind] = {
            "metrics": {key: float(np.mean([m[key] for m in played.episode_metrics])) for key in metrics},
            "agreement": agreement(predicted, played.actions, alive, phases, names),
        }
    env.close()
    venv.close()
    return result


def render(result: dict[str, Any], argv: Sequence[str], seconds: float) -> str:
    """The page.

    :param result: :func:`measure`'s result
    :param argv: the command line
    :param seconds: the wall time
    :return: Markdown
    """
    from sb3_ma2dbt.info import markdown

    clone = result["clone"]
    lines = [
        "# Where a clone of the scripted policy departs from it (escort mission)",
        "",
        f"Produced by `python -m sb3_ma2dbt.benchmarks.clone_agreement {' '.join(argv)}` in {seconds:.0f} s "
        "(one torch thread).",
        "",
        markdown(),
        "",
        f"MA2DBT cloned {clone['team_steps']:,} scripted team-steps (training-side seeds) to a teacher-forced token "
        f"accuracy of {clone['accuracy']:.3f} (nll {clone['nll']:.3f} per token). Then, on held-out seeds, the "
        "scripted policy played (*teacher's states*) or the clone played, sampling (*clone's states*); in every state "
        "the scripted policy said what it would do, and the table gives the share of live UAVs' sub-actions where "
        "the clone's most likely action (masks on) is the teacher's, overall and per phase of the scripted policy. "
        "This is beyond the paper: a diagnosis of the warm start.",
        "",
    ]
    for kind in ("teacher's states", "clone's states"):
        part = result[kind]
        table = part["agreement"]
        columns = [key for key in table["all"] if key not in ("share", "steps")]
        shown = ", ".join(f"{key} {value:.2f}" for key, value in part["metrics"].items())
        lines += [f"## The {kind}", "", f"Episodes' means: {shown}.", ""]
        lines.append("| phase | share of steps | " + " | ".join(columns) + " |")
        lines.append("|---|---:|" + "---:|" * len(columns))
        for phase, row in table.items():
            cells = " | ".join(f"{row[c]:.2f}" for c in columns)
            lines.append(f"| {phase} | {row['share']:.2f} | {cells} |")
        lines.append("")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> None:
    """Parse the command line, measure, print and write the page.

    :param argv: the arguments (default: ``sys.argv[1:]``)
    """
    from sb3_ma2dbt.benchmarks.escort_learning import parse_hyperparams
    from sb3_ma2dbt.common.save_util import write_page

    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(prog="python -m sb3_ma2dbt.benchmarks.clone_agreement", description=__doc__)
    parser.add_argument("--level", default="full", choices=["recon", "jam3", "jam6", "full"])
    parser.add_argument("--seed", type=int, default=0, help="training seed")
    parser.add_argument("--demos", type=int, default=64, help="scripted demonstration episodes")
    parser.add_argument("--epochs", type=int, default=5, help="cloning epochs")
    parser.add_argument("--episodes", type=int, default=16, help="held-out episodes of each kind")
    parser.add_argument("--max-cycles", type=int, default=1000, help="episode length")
    parser.add_argument("--hyperparams", nargs="*", default=[], help="MA2DBT arguments key:value")
    parser.add_argument("--out", default="docs/results/clone_agreement.md", help="the page (its JSON beside it)")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    hyperparams = parse_hyperparams(args.hyperparams)
    result = measure(args.level, args.seed, args.demos, args.epochs, args.episodes, hyperparams, args.max_cycles)
    page = render(result, argv, time.perf_counter() - start)
    out = write_page(args.out, page)
    write_page(pathlib.Path(out).with_suffix(".json"), json.dumps(result, indent=1))
    print(page)


if __name__ == "__main__":
    main()
