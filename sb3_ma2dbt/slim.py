"""``python -m sb3_ma2dbt.slim``: rewrite a saved model as a policy-only zip, for shipping a trained agent.

A full SB3 zip holds the optimizers' states next to the weights: Adam's two moments per weight make it about
three times the weights. The policy-only zip (:func:`~sb3_ma2dbt.common.save_util.save_policy_only`) drops
them; ``--float16`` also stores the parameters at half precision. The algorithm's own ``load`` reads the
result (``MAT.load("EscortEnv-v0.zip")``), ``predict`` acts as the saved policy does (with ``--float16``: with
its weights rounded), and ``learn`` goes on from fresh optimizer states.

Example (trained_agents/README.md)::

    python -m sb3_ma2dbt.slim trained_agents/mat/EscortEnv-v0_1/EscortEnv-v0.zip --float16
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from sb3_ma2dbt.common.save_util import save_policy_only
from sb3_ma2dbt.evaluate import load_model
from sb3_ma2dbt.zoo import register
from sb3_ma2dbt.zoo.errors import ZooInputError, report_errors

PROG = "sb3-ma2dbt-slim"


def slim(source: str | Path, dest: str | Path | None = None, float16: bool = False) -> tuple[int, int]:
    """Rewrite the zip ``source`` as a policy-only zip at ``dest`` (default: in place, atomically).

    :param source: a zip saved by one of this package's team algorithms
    :param dest: the zip to write (None: replace ``source``)
    :param float16: store the parameters as float16
    :return: the sizes in bytes before and after
    """
    register()
    source = Path(source)
    _, model = load_model(source)
    before = source.stat().st_size
    try:
        written = save_policy_only(model, source if dest is None else dest, float16=float16)
    except TypeError as error:
        raise ZooInputError(str(error)) from error
    return before, written.stat().st_size


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m sb3_ma2dbt.slim", description=__doc__.split("\n\n")[0])
    parser.add_argument("zip", help="the saved model")
    parser.add_argument("-o", "--out", default=None, help="the policy-only zip to write (default: replace ZIP)")
    parser.add_argument("--float16", action="store_true", help="store the parameters at half precision")
    return parser


def main(argv: Sequence[str] | None = None) -> None:
    """Parse the command line and rewrite the zip.

    :param argv: the arguments (None: ``sys.argv[1:]``)
    """
    args = _parser().parse_args(sys.argv[1:] if argv is None else argv)
    before, after = report_errors(PROG, lambda: slim(args.zip, args.out, args.float16))
    print(f"{args.out or args.zip}: policy-only{' (float16)' if args.float16 else ''}, {before:,} → {after:,} bytes")


if __name__ == "__main__":
    main()
