"""``python -m sb3_ma2dbt.train`` (console script ``sb3-ma2dbt-train``): the RL Zoo's training, our algorithms in.

Every flag is ``rl_zoo3.train``'s (``--algo --env -n -f --seed --eval-freq --save-freq -params
--env-kwargs -tb -optimize --storage --study-name --n-trials --n-jobs --sampler --pruner --trial-id`` …; see
``--help``), with these differences:

* ``--algo`` takes this package's ``ma2dbt ma2dt ma2t mat mappo ippo maddpg`` (and rl_zoo3's own); the
  default is ``ma2dbt``, and ``--env`` defaults to ``EscortEnv-v0``;
* ``--num-threads`` defaults to 1 (rl_zoo3 leaves torch's default): these models are small, and on a busy
  2-core machine two torch threads are much slower than one (``docs/results/threads.md``, ``docs/performance.md``);
* the default config (``-conf``) of our algorithms is ``zoo_configs/<algo>.yml``;
* a config key that the algorithm does not take, an unknown algorithm or env id, a missing config entry …
  is one line ``sb3-ma2dbt-train: error: …`` on stderr and exit status 1;
* ``ippo`` trains over SuperSuit's VecEnv (see :mod:`sb3_ma2dbt.zoo`), its budget in agent-steps.

A run lands in ``<log folder>/<algo>/<env>_<n>/``: the model ``<env>.zip``, ``<env>/config.yml`` (the
hyperparameters used), ``<env>/args.yml`` and ``<env>/command.txt``, plus ``evaluations.npz`` and
``best_model.zip`` when ``--eval-freq`` is on. ``docs/zoo.md`` walks through training, evaluation and tuning.

Example::

    python -m sb3_ma2dbt.train --algo ma2dbt --env EscortEnv-v0 -f logs --seed 0
    python -m sb3_ma2dbt.train --algo ma2dbt --env GoTogether-v0 -optimize --n-trials 20 \\
        --storage logs/tuning.log --study-name ma2dbt-go-together
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from sb3_ma2dbt.zoo import run_zoo_command

__all__ = ["main"]

#: Flags added when absent.
DEFAULTS = {"--algo": "ma2dbt", "--env": "EscortEnv-v0", "--num-threads": "1"}


def main(argv: Sequence[str] | None = None) -> None:
    """Run rl_zoo3's training with this package's algorithms and configs.

    :param argv: the arguments (None: ``sys.argv[1:]``)
    """
    import rl_zoo3.train

    run_zoo_command(
        "sb3-ma2dbt-train",
        rl_zoo3.train.train,
        sys.argv[1:] if argv is None else argv,
        defaults=DEFAULTS,
        train=True,
    )


if __name__ == "__main__":
    main()
