"""Empty goal: one player carries the ball from midfield and scores into an empty goal.

**This is a stand-in, not Google Research Football.** The MA2DBT paper's single-agent task (its Fig. 4)
is GRF's ``academy_empty_goal`` scenario. ``gfootball`` has no wheel on PyPI (its C++ engine needs SDL
and boost, and it pins gym <= 0.21), so the project does not depend on it. :class:`EmptyGoalEnv` is a
small numpy imitation with GRF's pitch coordinates, GRF's 19 actions, its scoring reward, its episode
ends and a ``simple115``-like observation; its ball and player physics are simple kinematics, not
GRF's engine, so results on it are *not* GRF results. When ``gfootball`` is importable,
``parallel_env(backend="gfootball")`` (or ``"auto"``) returns :class:`GFootballEmptyGoal`, a thin
adapter of the real scenario with the same agent name and spaces; gfootball is never imported
otherwise.

========================  ==========================================================================
Import                    ``from envs.empty_goal import parallel_env``
Agents                    ``player_0`` (a single agent in a ``ParallelEnv``)
Action space              ``Discrete(19)``: GRF's default action set (below)
Observation space         ``Box(-1.5, 1.5, (115,), float32)``: GRF ``simple115v2`` layout
State space               the observation space (the one player sees everything)
Reward                    +1 for a goal, 0 otherwise (GRF's ``scoring`` reward)
Termination               a goal, or the ball leaving play
Truncation                after ``max_cycles`` steps (400, GRF's ``game_duration`` for the academy)
========================  ==========================================================================

Pitch (GRF's coordinates)
    x in [-1, 1] from our goal to theirs, y in [-0.42, 0.42] with y < 0 at the top; the goal we
    attack is the segment x = 1, |y| <= 0.044. Our keeper stands still at (-1, 0); the other team
    has no players. The player starts near midfield, at (0, 0) plus a uniform jitter of +-0.05 in
    each coordinate drawn from the env's private generator (seeded by ``reset(seed=)``), with the
    ball at its feet.

Actions (GRF's names and numbers)
    ===  ====================  =======================================================================
    0    idle                  nothing changes
    1-8  left, top_left, top,  the running direction (sticky, as in GRF: kept until another
         top_right, right,     direction or ``release_direction``); it also sets where the player
         bottom_right,         faces
         bottom, bottom_left
    9    long_pass             with the ball: kick it where the player faces at speed 0.045 / step
    10   high_pass             with the ball: kick it where the player faces at speed 0.040 / step
                               (flat here: the stand-in has no ball height)
    11   short_pass            with the ball: kick it where the player faces at speed 0.025 / step
    12   shot                  with the ball: kick it at speed 0.06 / step towards the goal centre
                               (along the facing direction if the player faces away from the goal),
                               with a Gaussian angle error of sd 0.08 rad per unit of distance
    13   sprint                run at 0.015 / step instead of 0.010
    14   release_direction     stop running
    15   release_sprint        back to 0.010 / step
    16   sliding               a tackle: with no opponent it only stops the player, and a player
                               with the ball loses it (it rolls on at 0.01 / step)
    17   dribble               careful dribbling: 0.007 / step
    18   release_dribble       back to normal speed
    ===  ====================  =======================================================================

    A loose ball slows by a factor 0.96 per step; the player takes it back when it is within 0.02
    and at least 4 steps have passed since the player last kicked it. With the ball, the ball stays
    0.01 in front of the player's feet; running over the goal line between the posts scores too.

Observation (``simple115v2`` layout; absent players are -1)
    left team positions (11 x 2: our keeper, then the player), left team movement per step
    (11 x 2), right team positions and movements (44, all -1: no opponents), ball (x, y, z) and its
    movement (3 + 3, z = 0), ball ownership one-hot (none, left, right), active player one-hot (11,
    the player is index 1), game mode one-hot (7, always "normal").

Arguments
---------
``parallel_env(backend="standin", max_cycles=400, render_mode=None)``

:backend: ``"standin"`` (this numpy stand-in), ``"gfootball"`` (the real scenario; ImportError when
    gfootball is missing) or ``"auto"`` (gfootball when importable, else the stand-in)
:max_cycles: the horizon of the stand-in (for the gfootball adapter: the scenario's own length, 400,
    used only to tell truncation from termination)
:render_mode: stand-in: ``None``, ``"ansi"`` (``render()`` returns positions as text), ``"human"`` (prints
    them at every step) or ``"rgb_array"`` (a top-down RGB image of the pitch); gfootball: ``None``,
    ``"human"`` or ``"rgb_array"``
"""

from __future__ import annotations

import importlib
import importlib.util
import math
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

__all__ = ["ACTION_NAMES", "EmptyGoalEnv", "GFootballEmptyGoal", "gfootball_available", "parallel_env"]

#: GRF's default action set, in GRF's order.
ACTION_NAMES: tuple[str, ...] = (
    "idle",
    "left",
    "top_left",
    "top",
    "top_right",
    "right",
    "bottom_right",
    "bottom",
    "bottom_left",
    "long_pass",
    "high_pass",
    "short_pass",
    "shot",
    "sprint",
    "release_direction",
    "release_sprint",
    "sliding",
    "dribble",
    "release_dribble",
)
IDLE, LONG_PASS, HIGH_PASS, SHORT_PASS, SHOT = 0, 9, 10, 11, 12
SPRINT, RELEASE_DIRECTION, RELEASE_SPRINT, SLIDING, DRIBBLE, RELEASE_DRIBBLE = 13, 14, 15, 16, 17, 18
_DIAGONAL = 1.0 / math.sqrt(2.0)
#: Unit vectors (dx, dy) of the direction actions 1-8 (y < 0 is the top of the pitch).
DIRECTIONS: dict[int, tuple[float, float]] = {
    1: (-1.0, 0.0),
    2: (-_DIAGONAL, -_DIAGONAL),
    3: (0.0, -1.0),
    4: (_DIAGONAL, -_DIAGONAL),
    5: (1.0, 0.0),
    6: (_DIAGONAL, _DIAGONAL),
    7: (0.0, 1.0),
    8: (-_DIAGONAL, _DIAGONAL),
}
#: Kick speed (pitch units per step) of each kicking action.
KICK_SPEED: dict[int, float] = {LONG_PASS: 0.045, HIGH_PASS: 0.040, SHORT_PASS: 0.025, SHOT: 0.06}

PITCH_HALF_LENGTH = 1.0
PITCH_HALF_WIDTH = 0.42
GOAL_HALF_WIDTH = 0.044
RUN_SPEED = 0.010
SPRINT_SPEED = 0.015
DRIBBLE_SPEED = 0.007
SHOT_ANGLE_SD_PER_UNIT = 0.08
BALL_FRICTION = 0.96
SLIDING_BALL_SPEED = 0.01
CONTROL_RADIUS = 0.02
KICK_COOLDOWN = 4
BALL_OFFSET = 0.01
START_JITTER = 0.05
#: The player may run a little beyond the lines (as in GRF); positions are clipped there.
PLAYER_LIMIT_X, PLAYER_LIMIT_Y = 1.1, 0.5
OBS_SIZE = 115
OBS_BOUND = 1.5


class EmptyGoalEnv(ParallelEnv):
    """A numpy stand-in for GRF ``academy_empty_goal`` as a one-agent ``ParallelEnv`` (see the module docstring).

    :param max_cycles: the horizon: episodes are truncated after this many steps
    :param render_mode: ``None``, ``"ansi"``, ``"human"`` or ``"rgb_array"``
    """

    metadata: ClassVar[dict[str, Any]] = {
        "name": "empty_goal_standin_v0",
        "render_modes": ["ansi", "human", "rgb_array"],
        "is_parallelizable": True,
    }

    def __init__(self, max_cycles: int = 400, render_mode: str | None = None) -> None:
        if max_cycles < 1:
            raise ValueError(f"max_cycles must be at least 1, got {max_cycles}.")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"Unknown render_mode {render_mode!r}; choose one of {self.metadata['render_modes']}.")
        self.max_cycles = max_cycles
        self.render_mode = render_mode
        self.possible_agents: list[str] = ["player_0"]
        self.agents: list[str] = []
        self._rng = np.random.default_rng()
        self._observation_space = spaces.Box(-OBS_BOUND, OBS_BOUND, shape=(OBS_SIZE,), dtype=np.float32)
        self._action_space = spaces.Discrete(len(ACTION_NAMES))
        self.state_space = self._observation_space
        self.num_steps = 0
        self._place_at_kick_off(0.0, 0.0)

    def _place_at_kick_off(self, x: float, y: float) -> None:
        self.player = np.array([x, y], dtype=np.float64)
        self.player_velocity = np.zeros(2)
        self.facing = np.array([1.0, 0.0])
        self.direction = 0  # 0: not running, else the sticky direction action 1-8
        self.sprinting = False
        self.dribbling = False
        self.owned = True
        self.cooldown = 0
        self.ball = self.player + BALL_OFFSET * self.facing
        self.ball_velocity = np.zeros(2)

    def observation_space(self, agent: str) -> spaces.Box:
        """The observation space of the player.

        :param agent: the agent's name
        :return: the observation space
        """
        return self._observation_space

    def action_space(self, agent: str) -> spaces.Discrete:
        """The action space of the player: GRF's 19 actions.

        :param agent: the agent's name
        :return: the action space
        """
        return self._action_space

    def state(self) -> np.ndarray:
        """The global state, which is the player's ``simple115v2``-like observation.

        :return: float32 array in ``state_space``
        """
        obs = np.full(OBS_SIZE, -1.0, dtype=np.float32)
        obs[0:4] = (-1.0, 0.0, self.player[0], self.player[1])  # left team positions: keeper, player
        obs[22:26] = (0.0, 0.0, self.player_velocity[0], self.player_velocity[1])  # left team movements
        obs[88:91] = (self.ball[0], self.ball[1], 0.0)
        obs[91:94] = (self.ball_velocity[0], self.ball_velocity[1], 0.0)
        obs[94:115] = 0.0
        obs[95 if self.owned else 94] = 1.0  # ball ownership: none / left / right
        obs[97 + 1] = 1.0  # active player: index 1 of the left team
        obs[108] = 1.0  # game mode: normal
        return obs

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        """Kick off: the player near midfield with the ball at its feet.

        :param seed: seeds the env's private generator
        :param options: unused
        :return: observation and info of the player
        """
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        x, y = self._rng.uniform(-START_JITTER, START_JITTER, size=2)
        self._place_at_kick_off(float(x), float(y))
        self.num_steps = 0
        self.agents = list(self.possible_agents)
        return {"player_0": self.state()}, {"player_0": {}}

    def _kick(self, action: int) -> None:
        if action == SHOT and self.facing[0] > 0.0:
            to_goal = np.array([PITCH_HALF_LENGTH, 0.0]) - self.ball
            distance = float(np.linalg.norm(to_goal))
            angle = math.atan2(to_goal[1], to_goal[0]) + self._rng.normal(0.0, SHOT_ANGLE_SD_PER_UNIT * distance)
            heading = np.array([math.cos(angle), math.sin(angle)])
        else:
            heading = self.facing.copy()
        self.ball_velocity = KICK_SPEED[action] * heading
        self.owned = False
        self.cooldown = KICK_COOLDOWN

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """Apply one GRF action, move the player and the ball, and score.

        :param actions: ``{"player_0": action}`` with the action in ``[0, 18]``
        :return: observations, rewards, terminations, truncations, infos
        """
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset() first.")
        if "player_0" not in actions:
            raise ValueError("Missing action for 'player_0'.")
        action = int(actions["player_0"])
        if not 0 <= action < len(ACTION_NAMES):
            raise ValueError(f"Action {action} of 'player_0' is outside [0, {len(ACTION_NAMES) - 1}].")

        if action in DIRECTIONS:
            self.direction = action
        elif action == RELEASE_DIRECTION:
            self.direction = 0
        elif action == SPRINT:
            self.sprinting = True
        elif action == RELEASE_SPRINT:
            self.sprinting = False
        elif action == DRIBBLE:
            self.dribbling = True
        elif action == RELEASE_DRIBBLE:
            self.dribbling = False
        elif action == SLIDING:
            self.direction = 0
            if self.owned:
                self.ball_velocity = SLIDING_BALL_SPEED * self.facing
                self.owned = False
                self.cooldown = KICK_COOLDOWN
        elif action in KICK_SPEED and self.owned:
            self._kick(action)

        if self.direction:
            heading = np.array(DIRECTIONS[self.direction])
            speed = DRIBBLE_SPEED if self.dribbling else (SPRINT_SPEED if self.sprinting else RUN_SPEED)
            self.facing = heading
        else:
            heading, speed = np.zeros(2), 0.0
        previous_player = self.player.copy()
        self.player = np.clip(
            self.player + speed * heading, (-PLAYER_LIMIT_X, -PLAYER_LIMIT_Y), (PLAYER_LIMIT_X, PLAYER_LIMIT_Y)
        )
        self.player_velocity = self.player - previous_player

        previous_ball = self.ball.copy()
        if self.owned:
            self.ball = self.player + BALL_OFFSET * self.facing
            self.ball_velocity = self.ball - previous_ball
        else:
            self.ball = self.ball + self.ball_velocity
            self.ball_velocity = self.ball_velocity * BALL_FRICTION
            self.cooldown = max(self.cooldown - 1, 0)
            if self.cooldown == 0 and float(np.linalg.norm(self.ball - self.player)) < CONTROL_RADIUS:
                self.owned = True
                self.ball = self.player + BALL_OFFSET * self.facing
                self.ball_velocity = np.zeros(2)

        goal = False
        if self.ball[0] > PITCH_HALF_LENGTH:
            # Where the ball's path crossed the goal line decides between a goal and a ball out of play.
            fraction = (PITCH_HALF_LENGTH - previous_ball[0]) / (self.ball[0] - previous_ball[0])
            y_cross = previous_ball[1] + min(max(fraction, 0.0), 1.0) * (self.ball[1] - previous_ball[1])
            goal = abs(y_cross) <= GOAL_HALF_WIDTH
        out_of_play = not goal and (abs(self.ball[0]) > PITCH_HALF_LENGTH or abs(self.ball[1]) > PITCH_HALF_WIDTH)
        self.num_steps += 1
        terminated = goal or out_of_play
        truncated = self.num_steps >= self.max_cycles and not terminated
        observations = {"player_0": self.state()}
        rewards = {"player_0": 1.0 if goal else 0.0}
        infos: dict[str, dict] = {"player_0": {}}
        if terminated or truncated:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return observations, rewards, {"player_0": terminated}, {"player_0": truncated}, infos

    def render(self) -> str | np.ndarray | None:
        """Describe the player and the ball.

        :return: the text in ``"ansi"`` mode, a ``(84, 200, 3)`` uint8 top-down image of the pitch in
            ``"rgb_array"`` mode (100 pixels per pitch unit: grass green, goal mouth white, player red,
            ball black), ``None`` otherwise (``"human"`` prints the text)
        """
        if self.render_mode is None:
            return None
        if self.render_mode == "rgb_array":
            image = np.zeros((84, 200, 3), dtype=np.uint8)
            image[:] = (40, 140, 60)
            mouth = round(100 * GOAL_HALF_WIDTH)
            image[42 - mouth : 42 + mouth + 1, 198:] = 255
            for (x, y), colour in ((self.player, (220, 40, 40)), (self.ball, (0, 0, 0))):
                col = min(max(round(100 * (x + PITCH_HALF_LENGTH)), 1), 198)
                row = min(max(round(100 * (y + PITCH_HALF_WIDTH)), 1), 82)
                image[row - 1 : row + 2, col - 1 : col + 2] = colour
            return image
        text = (
            f"step {self.num_steps}: player ({self.player[0]:+.3f}, {self.player[1]:+.3f}) "
            f"ball ({self.ball[0]:+.3f}, {self.ball[1]:+.3f}) {'owned' if self.owned else 'loose'}"
        )
        if self.render_mode == "human":
            print(text)
            return None
        return text

    def close(self) -> None:
        """Nothing to release."""


def gfootball_available() -> bool:
    """Whether the real Google Research Football package can be imported.

    :return: True when ``gfootball`` is installed
    """
    return importlib.util.find_spec("gfootball") is not None


class GFootballEmptyGoal(ParallelEnv):
    """The real GRF ``academy_empty_goal`` as a one-agent ``ParallelEnv`` (needs ``gfootball``; optional).

    gfootball speaks the old gym API (``reset() -> obs``, ``step() -> obs, reward, done, info``); this
    adapter turns it into PettingZoo's, with GRF's ``simple115v2`` observation and 19 actions. An episode
    that ends after the scenario's 400 steps without a goal counts as truncated.

    :param scenario: the GRF scenario (``"academy_empty_goal"``; the thesis used ``"academy_empty_goal_close"``)
    :param render_mode: ``None``, ``"human"`` (GRF's window) or ``"rgb_array"``
    :param max_cycles: the scenario's episode length in steps (GRF's ``game_duration``, 400 for the academy);
        used to tell truncation from termination, it does not change the scenario
    """

    metadata: ClassVar[dict[str, Any]] = {
        "name": "gfootball_empty_goal_v0",
        "render_modes": ["human", "rgb_array"],
        "is_parallelizable": True,
    }

    def __init__(self, scenario: str = "academy_empty_goal", render_mode: str | None = None, max_cycles: int = 400) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"Unknown render_mode {render_mode!r}; choose one of {self.metadata['render_modes']}.")
        try:
            football_env = importlib.import_module("gfootball.env")
        except ImportError as error:
            raise ImportError(
                "GFootballEmptyGoal needs Google Research Football (`gfootball`), which is not installed (it has no "
                "PyPI wheel). Use parallel_env(backend='standin') for the numpy stand-in."
            ) from error
        self.scenario = scenario
        self.render_mode = render_mode
        self.max_cycles = max_cycles
        self._env = football_env.create_environment(
            env_name=scenario,
            representation="simple115v2",
            rewards="scoring",
            render=render_mode is not None,
            number_of_left_players_agent_controls=1,
        )
        self.possible_agents: list[str] = ["player_0"]
        self.agents: list[str] = []
        self._observation_space = spaces.Box(-np.inf, np.inf, shape=(OBS_SIZE,), dtype=np.float32)
        self._action_space = spaces.Discrete(len(ACTION_NAMES))
        self.state_space = self._observation_space
        self._last_obs = np.zeros(OBS_SIZE, dtype=np.float32)
        self.num_steps = 0

    def observation_space(self, agent: str) -> spaces.Box:
        """The observation space of the player (``simple115v2``).

        :param agent: the agent's name
        :return: the observation space
        """
        return self._observation_space

    def action_space(self, agent: str) -> spaces.Discrete:
        """The action space of the player: GRF's 19 actions.

        :param agent: the agent's name
        :return: the action space
        """
        return self._action_space

    def state(self) -> np.ndarray:
        """The last ``simple115v2`` observation (the player's view is global).

        :return: float32 array of length 115
        """
        return self._last_obs.copy()

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        """Reset the GRF scenario.

        :param seed: passed to gfootball's ``seed`` when it has one
        :param options: unused
        :return: observation and info of the player
        """
        if seed is not None and hasattr(self._env, "seed"):
            self._env.seed(seed)
        self._last_obs = np.asarray(self._env.reset(), dtype=np.float32).reshape(-1)[:OBS_SIZE]
        self.num_steps = 0
        self.agents = list(self.possible_agents)
        return {"player_0": self._last_obs.copy()}, {"player_0": {}}

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """Step the GRF scenario with the player's action.

        :param actions: ``{"player_0": action}`` with the action in ``[0, 18]``
        :return: observations, rewards, terminations, truncations, infos
        """
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset() first.")
        obs, reward, done, info = self._env.step(int(actions["player_0"]))
        self._last_obs = np.asarray(obs, dtype=np.float32).reshape(-1)[:OBS_SIZE]
        self.num_steps += 1
        reward = float(np.sum(reward))
        truncated = bool(done) and self.num_steps >= self.max_cycles and reward <= 0.0
        terminated = bool(done) and not truncated
        if done:
            self.agents = []
        return (
            {"player_0": self._last_obs.copy()},
            {"player_0": reward},
            {"player_0": terminated},
            {"player_0": truncated},
            {"player_0": dict(info) if isinstance(info, dict) else {}},
        )

    def render(self) -> np.ndarray | None:
        """GRF's own rendering.

        :return: an RGB frame in ``"rgb_array"`` mode, else ``None``
        """
        if self.render_mode == "rgb_array":
            return np.asarray(self._env.render(mode="rgb_array"))
        return None

    def close(self) -> None:
        """Close the GRF engine."""
        self._env.close()


def parallel_env(backend: str = "standin", **kwargs: Any) -> ParallelEnv:
    """Build the empty-goal ``ParallelEnv``: the numpy stand-in, or the real GRF scenario when asked and installed.

    :param backend: ``"standin"``, ``"gfootball"`` or ``"auto"`` (gfootball when importable, else the stand-in)
    :param kwargs: the arguments of :class:`EmptyGoalEnv` (or of :class:`GFootballEmptyGoal`)
    :return: the environment
    """
    if backend == "auto":
        backend = "gfootball" if gfootball_available() else "standin"
    if backend == "standin":
        return EmptyGoalEnv(**kwargs)
    if backend == "gfootball":
        return GFootballEmptyGoal(**kwargs)
    raise ValueError(f"Unknown backend {backend!r}; choose 'standin', 'gfootball' or 'auto'.")
