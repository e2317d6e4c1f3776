"""``python -m sb3_ma2dbt``: the README's first command trains, evaluates on held-out seeds and prints the table."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from sb3_ma2dbt.__main__ import main


def _table(text: str) -> dict[str, list[float]]:
    """Policy label → the means of its row."""
    rows = {}
    for line in text.splitlines():
        match = re.match(r"^(MA2DBT \(sampled\)|MA2DBT \(deterministic\)|random|scripted)\s+(.*)$", line)
        if match:
            rows[match.group(1)] = [float(m) for m in re.findall(r"(-?\d+\.\d+) ±", match.group(2))]
    return rows


def test_a_tiny_main_job_prints_every_row(capsys, tmp_path):
    main(["--timesteps", "256", "--n-envs", "2", "--eval-episodes", "2", "--save", str(tmp_path / "m.zip")])
    text = capsys.readouterr().out
    assert "level 'recon'" in text and "located radars" in text
    rows = _table(text)
    assert set(rows) == {"MA2DBT (sampled)", "MA2DBT (deterministic)", "random", "scripted"}
    assert all(len(values) == 3 for values in rows.values())
    assert rows["scripted"][0] > rows["random"][0]  # located radars: the scripted policy searches
    assert (tmp_path / "m.zip").is_file()


def test_a_toy_env_shows_returns(capsys):
    main(["--env", "CoordinationGame-v0", "--timesteps", "128", "--n-envs", "2", "--eval-episodes", "3"])
    rows = _table(capsys.readouterr().out)
    assert set(rows) == {"MA2DBT (sampled)", "MA2DBT (deterministic)", "random"}


def test_the_scripted_row_needs_no_zoo_extra(tmp_path):
    # README's first command installs `pip install -e .` (no rl_zoo3). The scripted row once imported
    # sb3_ma2dbt.evaluate, which needs it, and failed after the training; the other rows are the tiny job's above.
    code = (
        "import sys\nsys.modules['rl_zoo3'] = None\n"
        "import sb3_ma2dbt.__main__ as m\n"
        "print(m._scripted('recon', 1)[0]['located_radars'], 'sb3_ma2dbt.zoo' in sys.modules)\n"
    )
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=600, env=env)
    assert out.returncode == 0, out.stderr[-3000:]
    located, zoo = out.stdout.split()
    assert float(located) > 0 and zoo == "False"


@pytest.mark.slow
def test_the_default_main_job_learns_reconnaissance(capsys):
    """The defaults (20,000 team-steps, about 2 minutes here) locate more radars than random on held-out seeds."""
    main([])
    rows = _table(capsys.readouterr().out)
    assert rows["MA2DBT (sampled)"][0] > rows["random"][0] + 0.5
