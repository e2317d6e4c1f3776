"""Every benchmark page's "± std" over seeds is the sample standard deviation (``ddof = 1``,
``sb3_ma2dbt.common.evaluation.sample_std``): the pages of ``coordination`` and ``baseline_choice``, built from faked
runs (no training) whose scores are known, against the standard deviations computed by hand."""

import numpy as np

from sb3_ma2dbt.benchmarks import baseline_choice, coordination

# Three seeds scoring 0.2, 0.5, 0.8: mean 0.5, squared deviations 0.09 + 0 + 0.09 = 0.18, sample variance
# 0.18 / 2 = 0.09, sample std 0.3 (the population std, ddof = 0, would be sqrt(0.06) = 0.245).
SCORES = {0: 0.2, 1: 0.5, 2: 0.8}


def test_coordination_page_reports_the_sample_std(tmp_path, monkeypatch):
    class Fake:
        def __init__(self, seed):
            self.seed = seed

    monkeypatch.setattr(coordination, "train", lambda algo, env_kwargs, budget, seed: Fake(seed))
    monkeypatch.setattr(coordination, "evaluate", lambda model, env_kwargs: SCORES[model.seed])
    out = tmp_path / "coordination.md"
    coordination.main(["--budget", "16", "--seeds", "0", "1", "2", "--out", str(out)])
    page = out.read_text()
    for algo in ("ma2dbt-delight", "ma2dbt-vanilla", "ppo"):
        assert f"| {algo} | 0.500 ± 0.300 | 0.200, 0.500, 0.800 |" in page
    assert "sample standard\ndeviation (ddof = 1)" in page


def test_coordination_page_of_one_seed_has_no_spread(tmp_path, monkeypatch):
    monkeypatch.setattr(coordination, "train", lambda algo, env_kwargs, budget, seed: None)
    monkeypatch.setattr(coordination, "evaluate", lambda model, env_kwargs: 0.75)
    out = tmp_path / "coordination.md"
    coordination.main(["--budget", "16", "--seeds", "4", "--out", str(out)])
    assert "| ppo | 0.750 ± nan | 0.750 |" in out.read_text()


def test_baseline_choice_page_reports_the_sample_std(tmp_path, monkeypatch):
    # per baseline, its seeds' mean returns: gae 1, 2, 6 (mean 3, squared deviations 4 + 1 + 9 = 14, sample
    # std sqrt(7) = 2.6458); optimal -1, -1, -4 (mean -2, 1 + 1 + 4 = 6, sample std sqrt(3) = 1.7321)
    returns = {("gae", 0): 1.0, ("gae", 1): 2.0, ("gae", 2): 6.0}
    returns.update({("optimal", 0): -1.0, ("optimal", 1): -1.0, ("optimal", 2): -4.0})

    class Fake:
        def __init__(self, baseline, seed):
            self.key = (baseline, seed)

        def learn(self, budget):
            return self

    monkeypatch.setattr(baseline_choice, "make_model", lambda algo, env, k, seed, baseline: Fake(baseline, seed))
    monkeypatch.setattr(baseline_choice, "evaluate", lambda model, env, k: np.array([returns[model.key]] * 4))
    monkeypatch.setattr(baseline_choice, "random_returns", lambda env, k: np.array([-9.0, -11.0]))
    out = tmp_path / "deep" / "baseline_choice.md"
    baseline_choice.main(["--budget", "64", "--baselines", "gae", "optimal", "--out", str(out)])
    page = out.read_text()
    assert "| gae | 3.00 ± 2.65 | 1.00, 2.00, 6.00 |" in page
    assert "| optimal | -2.00 ± 1.73 | -1.00, -1.00, -4.00 |" in page
    assert "| (random policy) | -10.00 | | |" in page
