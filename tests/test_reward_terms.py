"""``benchmarks.reward_terms``: discounted sums by hand, terms that add up to the env's rewards and metrics, and the
page of a tiny runs folder whose numbers agree with the escort-learning evaluation."""

import json

import numpy as np
import pytest

from envs.escort import EscortVecEnv
from envs.escort.reward import TERMS
from sb3_ma2dbt.benchmarks import escort_learning, reward_terms
from sb3_ma2dbt.common.evaluation import random_batch_act


def test_discounted_sums_by_hand():
    terms = np.array([[1.0, 0.0], [2.0, 1.0], [0.0, 3.0]])
    # gamma 0.5: column 0 is 1 + 0.5 * 2 = 2; column 1 is 0.5 * 1 + 0.25 * 3 = 1.25; gamma 1: the plain sums
    assert np.allclose(reward_terms.discounted_sums(terms, [0.5, 1.0]), [[2.0, 1.25], [3.0, 4.0]])


def test_spearman_by_hand():
    assert reward_terms.spearman([1, 2, 3], [30, 20, 10]) == pytest.approx(-1.0)
    assert reward_terms.spearman([1, 2, 3, 4], [10, 20, 25, 100]) == pytest.approx(1.0)
    # ranks (1, 2, 3, 4) against (2, 1, 4, 3): d² = 1 + 1 + 1 + 1 = 4, rho = 1 - 6 * 4 / (4 * 15) = 0.6
    assert reward_terms.spearman([1, 2, 3, 4], [2, 1, 4, 3]) == pytest.approx(0.6)


def test_played_terms_add_up_to_the_rewards_and_the_metrics():
    venv = EscortVecEnv(3, seed=escort_learning.EVAL_SEED, level="recon", max_cycles=120, uav_rcs_m2=5.0)
    episodes = reward_terms.play_with_terms(random_batch_act(venv.nvec_agent, venv.n_agents, seed=1), venv)
    recon, success = TERMS.index("recon"), TERMS.index("success")
    for e in episodes:
        assert np.allclose(e["terms"].sum(axis=1), e["rewards"], rtol=1e-5, atol=1e-5)
        assert len(e["rewards"]) == e["metrics"]["episode_length"]
        assert e["terms"][:, recon].sum() == e["metrics"]["located_radars"]  # weight 1 per radar
        assert e["terms"][-1, success] == 10.0 * e["metrics"]["success"]
    summary = reward_terms.summarise(episodes, [0.9, 1.0])
    assert summary["return"]["1.0"] == pytest.approx(np.mean([e["rewards"].sum() for e in episodes]))
    by_hand = [sum(0.9**t * r for t, r in enumerate(e["rewards"])) for e in episodes]
    assert summary["return"]["0.9"] == pytest.approx(np.mean(by_hand))
    assert sum(summary["discounted"]["0.9"].values()) == pytest.approx(summary["return"]["0.9"])


def test_the_page_of_a_tiny_runs_folder(tmp_path):
    runs = tmp_path / "runs"
    argv = [*["--budget", "128", "--eval-every", "64", "--eval-episodes", "2", "--n-envs", "2", "--max-cycles", "60"]]
    argv += ["--seeds", "0", "1", "--workers", "1", "--runs", str(runs), "--out", str(tmp_path / "curves.md")]
    argv += ["--validation-episodes", "2", "--hyperparams", "n_steps:32", "batch_size:64", "gamma:0.99"]
    argv += ["policy_kwargs:dict(d_model=16)"]
    escort_learning.main(argv)
    out = tmp_path / "terms.md"
    reward_terms.main(["--runs", str(runs), "--episodes", "2", "--gammas", "0.9", "1.0", "--out", str(out)])
    page, data = out.read_text(), json.loads(out.with_suffix(".json").read_text())
    assert data["gamma"] == 0.99 and data["gammas"] == [0.9, 0.99, 1.0]
    assert [s["seed"] for s in data["seeds"]] == [0, 1]
    assert "## Reward terms, discounted (γ = 0.99)" in page and "| 0.99 (the runs') |" in page
    assert "## What the reward pays the scripted policy for succeeding" in page
    groups = data["scripted_by_outcome"]
    counted = sum(groups[k]["episodes"] for k in ("success", "failure") if groups[k])
    assert counted == 2 and data["references"]["scripted"]["success"] == pytest.approx(
        (groups["success"] or {"episodes": 0})["episodes"] / 2
    )
    # The final policy's undiscounted return and success are what the escort pages' evaluation measures
    from sb3_ma2dbt import MA2DBT

    import torch as th

    model = MA2DBT.load(runs / "recon" / "seed_1.zip")
    th.manual_seed(escort_learning.EVAL_SEED)
    ref = escort_learning.evaluate(model, "recon", 2, {"max_cycles": 60})
    final = data["seeds"][1]["final"]
    assert final["return"]["1.0"] == pytest.approx(np.mean(ref["return"]), rel=1e-5)
    assert final["success"] == pytest.approx(np.mean(ref["success"]))
    # with the pages' sampling seed and episodes: the run's own last curve point (taken after the final update, on
    # the policy that is saved, also when the budget is a whole number of rollouts as here), the same numbers
    last = json.loads((runs / "recon" / "seed_1.json").read_text())["curve"][-1]["sampled"]
    assert final["return"]["1.0"] == pytest.approx(last["return"], rel=1e-5)
    assert final["episode_length"] == pytest.approx(last["episode_length"])
    for policy in (final, data["references"]["scripted"], data["references"]["random"]):
        for g in ("0.9", "0.99", "1.0"):
            assert sum(policy["discounted"][g].values()) == pytest.approx(policy["return"][g])
    with pytest.raises(SystemExit):
        reward_terms.main(["--runs", str(tmp_path / "missing"), "--out", str(out)])


def test_by_outcome_splits_the_episodes_by_success():
    def episode(rewards, success):
        terms = np.zeros((len(rewards), len(TERMS)))
        terms[:, TERMS.index("jam")] = rewards
        return {"terms": terms, "rewards": np.asarray(rewards, float), "metrics": {"success": success}}

    # two failures (long, shaping only) and one success (short): by hand, gamma 0.5 and undiscounted
    episodes = [episode([1.0, 1.0, 1.0, 1.0], 0.0), episode([2.0, 2.0], 1.0), episode([0.0, 0.0, 4.0, 0.0], 0.0)]
    out = reward_terms.by_outcome(episodes, [0.5, 1.0])
    assert out["success"]["episodes"] == 1 and out["failure"]["episodes"] == 2
    assert out["success"]["return"]["0.5"] == pytest.approx(2.0 + 0.5 * 2.0)
    # failures: 1 + 0.5 + 0.25 + 0.125 = 1.875 and 0.25 * 4 = 1.0, mean 1.4375; undiscounted (4 + 4) / 2
    assert out["failure"]["return"]["0.5"] == pytest.approx(1.4375)
    assert out["failure"]["undiscounted"]["jam"] == pytest.approx(4.0)
    assert out["failure"]["episode_length"] == 4.0 and out["success"]["success"] == 1.0
    assert reward_terms.by_outcome(episodes[:1], [1.0])["success"] is None
    section = "\n".join(reward_terms._outcome_section(out, 0.5))
    assert "1 succeeded, 2 steps on average, 2 failed, 4 steps on average" in section
    assert "| `jam` | 3.000 | 4.000 | 1.438 | 4.000 |" in section
    assert "worth +1.562 against a failing one at γ = 0.5 (2.09x) and +0.000 undiscounted" in section


def test_spearman_of_a_constant_is_nan_without_a_warning(recwarn):
    assert np.isnan(reward_terms.spearman([1, 1, 1], [1, 2, 3]))
    assert not recwarn.list


def test_render_only_writes_the_page_again_from_its_json_with_a_note(tmp_path):
    from sb3_ma2dbt.benchmarks.escort_learning import EVAL_SEED

    fake = {"success": 0.5, "episode_length": 10.0, "undiscounted": dict.fromkeys(TERMS, 0.0)}
    fake["discounted"] = {"0.99": dict.fromkeys(TERMS, 0.0), "1.0": dict.fromkeys(TERMS, 0.0)}
    fake["return"] = {"0.99": 1.0, "1.0": 2.0}
    better = {**fake, "success": 0.75, "return": {"0.99": 1.5, "1.0": 3.0}}
    result = {
        "runs": "r", "level": "recon", "episodes": 2, "gamma": 0.99, "gammas": [0.99, 1.0], "hyperparams": {},
        "env_kwargs": {}, "wall_s": 1.0, "date": "2026-01-01", "references": {"random": fake, "scripted": better},
        "seeds": [{"seed": 0, "best_team_steps": 64, "best": better, "final": fake}],
    }  # fmt: skip
    out = tmp_path / "p.md"
    out.with_suffix(".json").write_text(json.dumps(result))
    reward_terms.main(["--runs", "gone", "--out", str(out), "--render-only", "--note", "Why it ran."])
    page = out.read_text()
    assert "Why it ran." in page and "--render-only" not in page and "--note" not in page and EVAL_SEED == 1_000_000
    assert "| 0 | 64 | 0.75 → 0.50 | 10 → 10 | 1.500 → 1.000 | 3.00 → 2.00 | yes |" in page
    assert "date 2026-01-01" in page


def test_a_page_measured_before_a_term_existed_renders_without_it(tmp_path):
    old_terms = [name for name in TERMS if name != "blind"]  # the JSON of a page measured before the blind term
    fake = {"success": 0.5, "episode_length": 10.0, "undiscounted": dict.fromkeys(old_terms, 0.0)}
    fake["discounted"] = {"0.99": dict.fromkeys(old_terms, 0.0), "1.0": dict.fromkeys(old_terms, 0.0)}
    fake["return"] = {"0.99": 1.0, "1.0": 2.0}
    result = {
        "runs": "r", "level": "recon", "episodes": 2, "gamma": 0.99, "gammas": [0.99, 1.0], "hyperparams": {},
        "env_kwargs": {}, "wall_s": 1.0, "date": "2026-01-01", "references": {"random": fake, "scripted": fake},
        "seeds": [{"seed": 0, "best_team_steps": 64, "best": fake, "final": fake}],
    }  # fmt: skip
    page = reward_terms.render(result, ["--runs", "r"])
    assert "| `success` |" in page and "`blind`" not in page
    assert "| 0 | 64 | 0.50 → 0.50 | 10 → 10 | 1.000 → 1.000 | 2.00 → 2.00 | – (equal success) |" in page


def test_the_blinding_section_from_real_scripted_jam3_episodes():
    episodes = reward_terms.scripted_with_terms("jam3", [escort_learning.EVAL_SEED, escort_learning.EVAL_SEED + 1], {})
    summary = reward_terms.summarise(episodes, [1.0])
    for key in reward_terms.BLINDING:
        assert summary["metrics"][key] == pytest.approx(np.mean([e["metrics"][key] for e in episodes]))
    assert summary["metrics"]["max_blinded"] <= summary["metrics"]["covering_radars"]
    quiet = {**summary, "metrics": {**summary["metrics"], "blinded_radars": 0.25, "max_blinded": 1.0}}
    seeds = [{"best": summary, "final": quiet}, {"best": summary, "final": summary}]
    lines = reward_terms._blinding_section(seeds, {"random": quiet, "scripted": summary})
    m = summary["metrics"]
    row = f"| MA2DBT, final | {m['covering_radars']:.2f} | {(0.25 + m['blinded_radars']) / 2:.2f} |"
    assert any(line.startswith(row) for line in lines), lines
    assert "| random | " + f"{m['covering_radars']:.2f} | 0.25 | 1.00 |" in "\n".join(lines)
    # summaries without these metrics (older pages), or a level where nobody jams: no section
    old = {k: v for k, v in summary.items() if k != "metrics"}
    assert reward_terms._blinding_section([{"best": old, "final": old}], {"random": old, "scripted": old}) == []
    calm = {**summary, "metrics": {**summary["metrics"], "max_blinded": 0.0}}
    assert reward_terms._blinding_section(seeds, {"random": quiet, "scripted": calm}) == []
