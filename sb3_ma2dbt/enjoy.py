"""``python -m sb3_ma2dbt.enjoy``: the RL Zoo's ``enjoy`` (watch a saved run play) with our algorithms in.

Every flag is ``rl_zoo3.enjoy``'s (``--algo --env -f --exp-id -n --n-envs --no-render --deterministic
--stochastic --load-best --load-checkpoint --env-kwargs --seed`` …), with these differences: ``--algo``
defaults to ``ma2dbt``, ``--env`` to ``EscortEnv-v0``, ``--num-threads`` to 1 and ``-f`` to ``logs``
(rl_zoo3's default folder ``rl-trained-agents`` would download from the Hugging Face hub); a missing run,
a zip of another algorithm or a file that is no model is one line ``sb3-ma2dbt-enjoy: error: …`` and exit status 1.

rl_zoo3 renders with ``render_mode="human"`` unless ``--no-render`` is given; an env without a ``human``
mode (``CoordinationGame-v0``) needs ``--no-render``. Actions come from ``model.predict`` without action
masks, as in rl_zoo3 (an escort jam slot that names no radar does nothing); ``python -m sb3_ma2dbt.evaluate``
passes the masks and measures the paper's metrics.

Example::

    python -m sb3_ma2dbt.enjoy --algo ma2dbt --env GoTogether-v0 -f logs --no-render -n 400
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from sb3_ma2dbt.zoo import run_zoo_command

__all__ = ["main"]

#: Flags added when absent.
DEFAULTS = {"--algo": "ma2dbt", "--env": "EscortEnv-v0", "-f": "logs", "--num-threads": "1"}


def main(argv: Sequence[str] | None = None) -> None:
    """Run rl_zoo3's ``enjoy`` with this package's algorithms registered.

    :param argv: the arguments (None: ``sys.argv[1:]``)
    """
    import rl_zoo3.enjoy

    run_zoo_command("sb3-ma2dbt-enjoy", rl_zoo3.enjoy.enjoy, sys.argv[1:] if argv is None else argv, defaults=DEFAULTS)


if __name__ == "__main__":
    main()
