"""``MA2DBT("EscortEnv-v0").learn()`` with no arguments learns something real on the full mission (slow).

Issue 14, item 5: the defaults (100,000 team-steps on one batched escort env, the full mission) end in a
policy that beats the uniformly random policy on located radars and jamming efficiency on held-out layouts
(16 episodes, seeds 1,000,000 and up, masks on). Measured on 2026-12-16 (seed 0, 1,038 s at load 2-3 on the
2-core machine): located radars 2.06 sampled / 2.63 deterministic against random's 0.56; jamming efficiency
0.032 / 0.017 against 0.004. The margins below are well inside those gaps.
"""

import numpy as np
import pytest
import torch as th

from envs.escort import EscortVecEnv
from sb3_ma2dbt import MA2DBT
from sb3_ma2dbt.common.evaluation import evaluate_batch, model_batch_act, random_batch_act

EVAL_SEED = 1_000_000


def _scores(act_for) -> dict[str, float]:
    venv = EscortVecEnv(16, seed=EVAL_SEED)
    results = evaluate_batch(act_for(venv), venv)
    return {key: float(np.mean([r[key] for r in results])) for key in ("located_radars", "jamming_efficiency")}


def _train(total_timesteps: int | None) -> MA2DBT:
    model = MA2DBT("EscortEnv-v0", seed=0)
    return model.learn() if total_timesteps is None else model.learn(total_timesteps)


@pytest.fixture
def one_thread():
    """One torch thread, as measured (the machine's other jobs do not slow it many times over)."""
    before = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(before)


@pytest.mark.slow
def test_the_defaults_beat_random_on_the_full_mission(one_thread):
    model = _train(None)
    trained = _scores(lambda venv: model_batch_act(model, deterministic=False))
    random = _scores(lambda venv: random_batch_act(venv.nvec_agent, venv.n_agents, EVAL_SEED))
    assert trained["located_radars"] > random["located_radars"] + 0.5
    assert trained["jamming_efficiency"] > random["jamming_efficiency"] + 0.01
