"""``python -m sb3_ma2dbt.record_video``: an mp4 of one episode of a saved policy, from the env's ``rgb_array``.

The policy is a run (``--algo A -f logs [--exp-id N]``, as in rl_zoo3's ``record_video``), a zip
(``--zip PATH``) or, on ``EscortEnv-v0``, the scripted policy (``--scripted``). It plays one episode of the
env built with ``render_mode="rgb_array"`` (the run's env kwargs, updated by ``--env-kwargs``) from seed
``--seed``, for at most ``-n`` decisions, and every frame — the first one after ``reset``, then one per
step — is streamed to ``<output folder>/<name>.mp4`` through ffmpeg (``imageio-ffmpeg``, which ``moviepy``
brings). An env without an ``rgb_array`` render mode (``CoordinationGame-v0``: text only) is a one-line error.

rl_zoo3's own ``record_video`` records a fixed number of steps of a VecEnv through moviepy; this one records
whole episodes of our team view and passes the env's action masks to the policy, as
``python -m sb3_ma2dbt.evaluate`` does.

Example::

    python -m sb3_ma2dbt.record_video --algo ma2dbt --env EscortEnv-v0 -f logs -o videos
    python -m sb3_ma2dbt.record_video --scripted --env EscortEnv-v0 -o videos --seed 3
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from sb3_ma2dbt.common.evaluation import ModelActor, ScriptedActor, evaluate_actor
from sb3_ma2dbt.evaluate import check_spaces, load_model
from sb3_ma2dbt.zoo import (
    ZooInputError,
    check_algorithm,
    check_env_id,
    find_model,
    parse_kwargs,
    register,
    report_errors,
    saved_env_kwargs,
)

__all__ = ["main", "record_episode"]

PROG = "sb3-ma2dbt-record-video"


def _even(frame: np.ndarray) -> np.ndarray:
    """Pad a frame to even height and width (H.264 with yuv420p needs them).

    :param frame: ``(H, W, 3)`` uint8
    :return: the padded frame
    """
    pad_h, pad_w = frame.shape[0] % 2, frame.shape[1] % 2
    if pad_h or pad_w:
        frame = np.pad(frame, ((0, pad_h), (0, pad_w), (0, 0)), mode="edge")
    return frame


def record_episode(actor: Any, env: gym.Env, path: str | Path, seed: int, max_steps: int, fps: int) -> int:
    """Play one episode and stream its frames to an mp4.

    The episode is :func:`~sb3_ma2dbt.common.evaluation.evaluate_actor`'s (the env and torch's and numpy's generators
    seeded with ``seed``), which renders a frame after the reset and after each step.

    :param actor: ``reset(env)`` and ``actor(obs, env) -> action`` (see :mod:`sb3_ma2dbt.common.evaluation`)
    :param env: a team view built with ``render_mode="rgb_array"``
    :param path: the mp4 to write
    :param seed: the episode's seed
    :param max_steps: stop after this many decisions (the episode may end first)
    :param fps: frames per second of the video
    :return: the number of frames written
    :raises ZooInputError: when the env's ``render()`` gives no ``(H, W, 3)`` array
    """
    import imageio_ffmpeg

    writer: Any = None
    frames = 0

    def send_frame(env: gym.Env) -> None:
        nonlocal writer, frames
        frame = env.render()
        if writer is None:  # the reset's frame: check it and start ffmpeg at its size
            if not isinstance(frame, np.ndarray) or frame.ndim != 3 or frame.shape[2] != 3:
                raise ZooInputError(f"the env's render() gave {type(frame).__name__}, not an (H, W, 3) rgb array")
            height, width = _even(frame).shape[:2]
            Path(path).parent.mkdir(parents=True, exist_ok=True)
            writer = imageio_ffmpeg.write_frames(str(path), (width, height), fps=fps, macro_block_size=1)
            writer.send(None)  # start ffmpeg
        writer.send(np.ascontiguousarray(_even(frame)))
        frames += 1

    try:
        evaluate_actor(actor, env, [seed], max_steps=max_steps, watch=send_frame)
    finally:
        if writer is not None:
            writer.close()
    return frames


def _parser() -> argparse.ArgumentParser:
    """The command line's parser."""
    parser = argparse.ArgumentParser(prog="python -m sb3_ma2dbt.record_video", description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="EscortEnv-v0", help="env id (default: EscortEnv-v0)")
    parser.add_argument("--algo", default=None, help="algorithm of the run in -f (with --zip: the zip's algorithm)")
    parser.add_argument("-f", "--folder", default="logs", help="log folder of the runs (default: logs)")
    parser.add_argument("--exp-id", type=int, default=0, help="run number <env>_<N> (default 0: the latest)")
    parser.add_argument("--load-best", action="store_true", help="the run's best_model.zip instead of the final model")
    parser.add_argument("--load-checkpoint", type=int, default=None, help="the run's rl_model_<N>_steps.zip instead")
    parser.add_argument("--zip", default=None, metavar="PATH", help="a model zip instead of a run")
    parser.add_argument("--scripted", action="store_true", help="the escort env's scripted policy instead of a model")
    parser.add_argument("-o", "--output-folder", default=None, help="folder of the mp4 (default: <run>/videos or videos)")
    parser.add_argument("-n", "--n-timesteps", type=int, default=1000, help="at most this many decisions (default 1000)")
    parser.add_argument("--seed", type=int, default=0, help="the episode's seed (default 0)")
    parser.add_argument("--stochastic", action="store_true", help="sample actions instead of the most likely ones")
    parser.add_argument("--env-kwargs", nargs="+", metavar="KEY:VALUE", help="env kwargs (values read as YAML)")
    parser.add_argument("--fps", type=int, default=10, help="frames per second (default 10)")
    parser.add_argument("--device", default="cpu", help="torch device (default cpu)")
    return parser


def run(args: argparse.Namespace) -> Path:
    """Record the episode the command line describes.

    :param args: the parsed command line
    :return: the mp4's path
    """
    register()
    check_env_id(args.env)
    env_kwargs = parse_kwargs(args.env_kwargs)
    sources = sum([args.scripted, args.zip is not None, args.algo is not None and args.zip is None])
    if sources != 1:
        raise ZooInputError("record one policy: pass --algo (a run in -f), --zip PATH, or --scripted")
    if args.scripted:
        if args.env != "EscortEnv-v0":
            raise ZooInputError(f"--scripted: the scripted policy exists for EscortEnv-v0 only, not {args.env}")
        actor: Any = ScriptedActor()
        name, folder = f"scripted-{args.env}-seed{args.seed}", Path(args.output_folder or "videos")
    elif args.zip is not None:
        algo, model = load_model(args.zip, args.algo, args.device)
        actor = ModelActor(model, deterministic=not args.stochastic)
        name, folder = f"{algo}-{Path(args.zip).stem}-seed{args.seed}", Path(args.output_folder or "videos")
    else:
        check_algorithm(args.algo)
        path, run_folder = find_model(args.folder, args.algo, args.env, args.exp_id, args.load_best, args.load_checkpoint)
        algo, model = load_model(path, args.algo, args.device)
        actor = ModelActor(model, deterministic=not args.stochastic)
        env_kwargs = {**saved_env_kwargs(run_folder, args.env), **env_kwargs}
        name = f"{algo}-{Path(run_folder).name}-{Path(path).stem}-seed{args.seed}"
        folder = Path(args.output_folder or Path(run_folder) / "videos")
    probe = gym.make(args.env, **env_kwargs)
    modes = list(probe.metadata.get("render_modes", []))
    probe.close()
    if "rgb_array" not in modes:
        raise ZooInputError(f"{args.env} cannot render rgb_array frames (its render modes: {modes}); pick an env that can")
    env = gym.make(args.env, render_mode="rgb_array", **env_kwargs)
    if isinstance(actor, ModelActor):
        check_spaces(name, actor.model, env, args.env, env_kwargs)
    video = folder / f"{name}.mp4"
    frames = record_episode(actor, env, video, args.seed, args.n_timesteps, args.fps)
    env.close()
    print(f"Wrote {video} ({frames} frames, {frames / args.fps:.1f} s at {args.fps} fps)")
    return video


def main(argv: Sequence[str] | None = None) -> None:
    """Parse the command line and record.

    :param argv: the arguments (None: ``sys.argv[1:]``)
    """
    args = _parser().parse_args(sys.argv[1:] if argv is None else argv)
    report_errors(PROG, lambda: run(args))


if __name__ == "__main__":
    main()
