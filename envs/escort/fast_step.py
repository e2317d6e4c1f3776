"""A compiled fast path for :meth:`envs.escort.env.EscortEnv.step`: the common path of a step in two C calls.

Why. A step of the numpy implementation is ~200 small numpy operations, whose fixed cost per call alone keeps it
above the goal of 200 us (5,000 team-steps/s for 6 UAVs, issue 4) whatever the vectorisation
(``docs/performance.md``; both steps' speed today: ``docs/results/escort_env.md``). Here
the whole step except the action checks and the random draws is plain C99 (``fast_step.c``, beside this module),
compiled once with the system C compiler by :func:`envs.native.build` into the package's cache folder and called through
``ctypes``. Without a compiler :func:`load_library` returns None with one warning and the env uses numpy.

What runs where, per step (the numpy methods of the env named in brackets):

1. Python: the action checks (``_parse_actions``, unchanged), then the step's uniforms from the env's own
   ``np_random`` (``random(out=...)``: the same draws as the numpy path's ``random(size)``);
2. C, phase 0: flight and scan, jamming orders (``_decode_jamming``), the radar picture (``_radar_picture``,
   eqs. 7-10 with the same table interpolation as ``np.interp``), the safe streak, looks, tracks, fire and kills
   (``_looks_and_fire``) and the capture mask; it returns the number of captures ``e``;
3. Python: ``e`` Gaussian bearing noises from ``np_random`` (as the numpy path draws them);
4. C, phase 1: cross-location and knowledge (``_reconnaissance``, with ``_update_coverage``), then the bomber,
   success, metrics, the reward terms, observations and action masks. When a radar joins the threat ranking it stops
   before the bomber; Python runs ``_update_ranking`` (numpy, rare) and C phase 2 finishes the step.

Equivalence. The C code performs the numpy path's floating-point operations in the same order, with numpy's ``mod``
and pairwise-summation rules, ``-ffp-contract=off`` (no fused multiply-adds) and the C library's ``sin``, ``cos``,
``atan2``, ``acos``, ``hypot``, ``log10``, ``exp`` and ``pow``, which numpy's float64 loops call too on x86-64
without AVX-512 (checked bit for bit on the development machine; numpy's SVML loops on AVX-512 may differ in the
last bit). The one sum whose order numpy does not pin is the ``einsum`` over the jammers of a radar (its inner loop
depends on strides and the SIMD build): C sums even and odd jammers in two lanes, as numpy 2.4 does on AVX2 for
up to seven jammers. On the development machine the two paths agree bit for bit in every trajectory of
``tests/test_escort_fast.py``; the tests still allow 1e-12 on float64 values (one float32 rounding on observations)
and require everything discrete to be equal. A last-bit difference could flip a random comparison only with a
probability of ~1e-16 per comparison.

State. The env's per-episode state arrays (``uav_pos``, ``alive``, ``track_streak``, the reconnaissance rings, ...)
are bound at ``reset`` to buffers owned by :class:`FastStep` and updated in place by C; scalars (``t``,
``point_safe``, ``bomber_phase``, ...) are copied back to the env after each step, and ``env._m`` becomes a live
view of C's counters (:class:`Counters`). Numpy code that rebinds an attribute (``_update_ranking``) is followed by
:meth:`FastStep.adopt`, which copies the new arrays into the buffers. So, in the compiled path, a state array read
from the env is a live view (copy it to keep a snapshot), and tests that edit the state must do it in place
(``env.uav_pos[:] = ...``, as the numpy path allows too).

Layout: C reads one int64 table ``P`` of addresses (named by ``_POINTERS``) whose ``KD``, ``KI``, ``S``, ``SD`` and
``M`` entries point at the double constants (``_KD``), int constants (``_KI``), int scalars (``_S``), double scalars
(``_SD``) and counters (``_M``); the C ``#define`` lines for all these names are generated from the Python tuples, so
the two sides cannot disagree.
"""

from __future__ import annotations

import ctypes
import os
import pathlib
import subprocess
import tempfile
import warnings
from collections.abc import Iterator, MutableMapping
from typing import TYPE_CHECKING

import numpy as np

from envs import native
from envs.escort import reward

if TYPE_CHECKING:
    from envs.escort.env import EscortEnv

__all__ = ["Counters", "FastStep", "load_library"]

# Names of the C tables' entries (each becomes a ``#define`` in the C source, in this order).
_KD = (
    "HALF INV_DIAG START_X START_Y REL_X REL_Y WAY_X WAY_Y NOISE INV_NOISE C_JAM G_T BW HALF_BW SIDE_K SAFE_PD "
    "SCAN_DEPTH COS_HALF RECON_Q CROSS_LO CROSS_HI FIRE_RANGE KILL_P RELOAD_S BOMBER_SPEED SAFE_TIME INV_TOP_SPEED "
    "INV_TOP_POWER JAM_RANGE INV_HOLD COV_R COV_R2 COV_BIG "
    "COV_BB COV_SBIG COV_DISC COV_PI_BB_DISC TABLE_X0 TABLE_STEP DIAG TOP_SPEED JAM_POWER_MAX BAND_CAPS_F"
).split()
_KI = (
    "N R F K NSLOTS OBS_DIM TAIL NACT MASK_W HAS_RECON HAS_JAM PAPER COL_SCAN COL_JAM OFF_JAM SMOOTH CONFIRM "
    "BAND_CAPS MAX_CYCLES LEVEL_RECON TABLE_LEN STATE_DIM CLOSING_POTENTIAL"
).split()
_S = (
    "T POINT_SAFE SAFE_STREAK MAX_STREAK PHASE ALL_ALIVE ANY_ALIVE ANY_JAM RELOADING AT_EDGE NRANK SUCCESS "
    "TERMINATED TRUNCATED KILLED NEWLY EVENTS"
).split()
#: the float scalars: the episode's ``jam_effect_sum``, then the step's reward terms (weighed in Python, in
#: ``envs/escort/reward.py``: one reward for both steps)
_SD = ["JAM_SUM"] + ["TERM_" + name.upper() for name in reward.TERMS]
#: where the reward terms sit in ``_SD``
SD_TERMS = slice(1, 1 + len(reward.TERMS))
#: the env's counters (``env._m``) kept by C, in ``_M`` order, then the float one in ``SD``
_M = (
    "recon_results results_used fixes fixes_cooperative blue_guided_fire jammed_radar_steps cooperative_jam_steps "
    "uav_losses success blinded_radar_steps max_blinded"
).split()
#: env attribute -> dtype: the state arrays C updates in place (bound to FastStep's buffers at reset)
_STATE = {
    "uav_pos": np.float64,
    "scan_dir": np.float64,
    "_scan_u": np.float64,
    "heading": np.int64,
    "speed": np.float64,
    "alive": np.bool_,
    "jam_target": np.int64,
    "jam_power": np.float64,
    "jam_band": np.int64,
    "jam_effective": np.bool_,
    "_jam_any_row": np.bool_,
    "fire_reload": np.float64,
    "bomber_pos": np.float64,
    "track_streak": np.int64,
    "tracked": np.bool_,
    "warned": np.bool_,
    "captured_now": np.bool_,
    "captures": np.int64,
    "_buf_pos": np.float64,
    "_buf_u": np.float64,
    "_buf_uav": np.int64,
    "_buf_used": np.bool_,
    "_buf_valid": np.bool_,
    "_buf_next": np.int64,
    "_fix_sum": np.float64,
    "_fix_count": np.int64,
    "estimate": np.float64,
    "located": np.bool_,
    "band_known": np.bool_,
    "ranked": np.bool_,
    "_rank_lookup": np.int64,
    "_slot_template": np.float64,
    "coverage": np.float64,
    "_est_to_point": np.float64,
    "jam_effect": np.float64,
    "pd_point": np.float64,
    "pd_bomber": np.float64,
    "_nearest": np.float64,
    "radar_pos": np.float64,
    "_band_ext": np.int64,
    "fire_pos": np.float64,
    "covers": np.bool_,
}
_CONST = ["SPEED_TABLE", "MOVE_TABLE", "ROT_TABLE", "JAM_POWERS", "SIGNAL_UNIT", "TABLE_DB", "TABLE_PD", "OFFSETS", "DIRS"]
_IO = ["KD", "KI", "S", "SD", "M", "ACT", "U", "NOISE_IN", "OBS", "MASK", "RANK"]
_SCRATCH = ["W_PD", "W_RT", "W_DT", "W_ACTIVE", "W_EV", "W_OBSP", "W_OBSU", "W_NFIX", "W_SX", "W_SY", "W_USED",
            "W_OK", "W_ROWX", "W_ROWY", "W_BIN", "W_VALID", "W_KILLED", "W_PER", "W_HOLD"]  # fmt: skip
_POINTERS = [name.upper().lstrip("_") for name in _STATE] + _CONST + _IO + _SCRATCH


def _defines() -> str:
    lines = []
    for prefix, names in (("KD", _KD), ("KI", _KI), ("S", _S), ("SD", _SD), ("M", [x.upper() for x in _M]), ("P", _POINTERS)):
        lines += [f"#define {prefix}_{name} {i}" for i, name in enumerate(names)]
    return "\n".join(lines) + "\n"


def _source() -> str:
    """The C source compiled: the ``#define`` lines of ``_defines``, then ``fast_step.c`` (shipped beside this module)."""
    return native.source(__package__, "fast_step.c", prefix=_defines())


_FLAGS = ["-O2", "-std=c99", "-ffp-contract=off", "-fno-fast-math", "-fPIC", "-shared"]
_LIBRARY: ctypes.CDLL | None = None
_LOAD_TRIED = False
_ERROR = ""


def load_library() -> ctypes.CDLL | None:
    """The compiled step, built on first use; None (with one warning) when it cannot be built.

    :return: the loaded library, or None
    """
    global _LIBRARY, _LOAD_TRIED, _ERROR
    if _LOAD_TRIED:
        return _LIBRARY
    _LOAD_TRIED = True
    errors = []
    user = os.getuid() if hasattr(os, "getuid") else 0
    for directory in (native.cache_dir(), pathlib.Path(tempfile.gettempdir()) / f"sb3_ma2dbt-{user}"):
        try:
            lib = ctypes.CDLL(str(native.build(_source(), "escort_step", directory, _FLAGS)))
        except (OSError, RuntimeError, subprocess.SubprocessError) as error:
            errors.append(f"{directory}: {error}")
            continue
        lib.escort_step.restype = ctypes.c_int
        lib.escort_step.argtypes = [ctypes.c_void_p, ctypes.c_int]
        lib.escort_state.restype = None
        lib.escort_state.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
        lib.escort_step_batch.restype = None
        lib.escort_step_batch.argtypes = [ctypes.c_void_p, ctypes.c_int64, ctypes.c_int, ctypes.c_void_p]
        lib.escort_state_batch.restype = None
        lib.escort_state_batch.argtypes = [ctypes.c_void_p, ctypes.c_int64, ctypes.c_int64, ctypes.c_void_p]
        _LIBRARY = lib
        return lib
    _ERROR = "; ".join(errors)
    warnings.warn(
        "envs.escort: the compiled step could not be built, so EscortEnv uses the (slower) numpy step. " + _ERROR,
        RuntimeWarning,
        stacklevel=2,
    )
    return None


def load_error() -> str:
    """Why :func:`load_library` returned None (empty if it did not, or was not called)."""
    return _ERROR


class Counters(MutableMapping):
    """``env._m`` in the compiled path: the episode counters, read from and written to C's arrays.

    :param ints: the integer counters (``_M`` order)
    :param floats: the float scalars; ``floats[0]`` is ``jam_effect_sum``
    """

    def __init__(self, ints: np.ndarray, floats: np.ndarray) -> None:
        self._ints = ints
        self._floats = floats
        self._index = {name: i for i, name in enumerate(_M)}

    def __getitem__(self, key: str) -> int | float:
        if key == "jam_effect_sum":
            return float(self._floats[0])
        return int(self._ints[self._index[key]])

    def __setitem__(self, key: str, value: float) -> None:
        if key == "jam_effect_sum":
            self._floats[0] = value
        else:
            self._ints[self._index[key]] = value

    def __delitem__(self, key: str) -> None:
        raise TypeError("the episode counters cannot be deleted")

    def __iter__(self) -> Iterator[str]:
        yield from _M[:5]
        yield "jam_effect_sum"
        yield from _M[5:]

    def __len__(self) -> int:
        return len(_M) + 1


class FastStep:
    """The buffers and the C calls of one env's compiled step (see the module docstring).

    :param env: the env (its configuration and derived constants are read once)
    :param lib: the loaded library (:func:`load_library`)
    """

    def __init__(self, env: EscortEnv, lib: ctypes.CDLL) -> None:
        from envs.escort.env import _DIRECTIONS

        cfg = env.cfg
        n, r, f, k = env.n_agents, cfg.n_radars, cfg.n_fire_units, cfg.recon_buffer
        self._fn = lib.escort_step
        kd = dict.fromkeys(_KD, 0.0)
        kd.update(HALF=cfg.map_half_size_km, INV_DIAG=1.0 / env._map_diag)
        kd.update(START_X=env.start_centre[0], START_Y=env.start_centre[1])
        kd.update(REL_X=env.release_point[0], REL_Y=env.release_point[1])
        kd.update(WAY_X=env.bomber_waypoint[0], WAY_Y=env.bomber_waypoint[1])
        kd.update(NOISE=env._noise, INV_NOISE=env._inv_noise, C_JAM=env._c_jam, G_T=env._g_t)
        kd.update(BW=cfg.radar_beamwidth_deg, HALF_BW=0.5 * cfg.radar_beamwidth_deg, SIDE_K=cfg.sidelobe_k)
        kd.update(SAFE_PD=cfg.safe_pd, SCAN_DEPTH=env._scan_depth, COS_HALF=env._cos_half_width)
        kd.update(RECON_Q=cfg.recon_probability, CROSS_LO=env._cos_cross[0], CROSS_HI=env._cos_cross[1])
        kd.update(FIRE_RANGE=cfg.fire_range_km, KILL_P=cfg.fire_kill_probability, RELOAD_S=cfg.fire_reload_s)
        kd.update(BOMBER_SPEED=cfg.bomber_speed_kms, SAFE_TIME=cfg.release_safe_time_s)
        kd.update(INV_TOP_SPEED=env._inv_top_speed, INV_TOP_POWER=env._inv_top_power)
        kd.update(JAM_RANGE=cfg.jam_range_km, INV_HOLD=1.0 / (0.6 * cfg.jam_range_km))
        # physics.disc_coverage_fraction's constants, computed as it computes them
        radius, big = float(cfg.release_area_radius_km), np.float64(env._bomber_range)
        kd.update(COV_R=radius, COV_R2=radius**2, COV_BIG=big, COV_BB=np.square(big), COV_SBIG=np.maximum(big, 1e-12))
        kd.update(COV_DISC=np.pi * radius**2, COV_PI_BB_DISC=np.pi * np.square(big) / (np.pi * radius**2))
        kd.update(TABLE_X0=env._table_db[0], TABLE_STEP=(env._table_db[-1] - env._table_db[0]) / (env._table_db.size - 1))
        kd.update(DIAG=env._map_diag, TOP_SPEED=env._speeds[-1], JAM_POWER_MAX=env._jam_power_max)
        kd.update(BAND_CAPS_F=cfg.captures_for_band)
        ki = dict.fromkeys(_KI, 0)
        ki.update(N=n, R=r, F=f, K=k, NSLOTS=env.n_slots, OBS_DIM=env.obs_dim, TAIL=env._tail, NACT=env.nvec.size)
        ki.update(MASK_W=int(env._offsets[-1]), HAS_RECON=int(env.has_recon), HAS_JAM=int(env.has_jam))
        ki.update(PAPER=int(env.variant == "paper"), COL_SCAN=env._col_scan, COL_JAM=env._col_jam)
        ki.update(CLOSING_POTENTIAL=int(cfg.closing_potential))
        ki.update(OFF_JAM=int(env._offsets[env._col_jam]) if env.has_jam else 0, SMOOTH=int(cfg.smooth_gain))
        ki.update(CONFIRM=cfg.track_confirm_looks, BAND_CAPS=cfg.captures_for_band, MAX_CYCLES=env.max_cycles)
        ki.update(LEVEL_RECON=int(env.level == "recon"), TABLE_LEN=env._table_db.size, STATE_DIM=env.state_dim)
        self.kd = np.array([kd[name] for name in _KD], dtype=np.float64)
        self.ki = np.array([ki[name] for name in _KI], dtype=np.int64)
        self.s = np.zeros(len(_S), dtype=np.int64)
        self.sd = np.zeros(len(_SD), dtype=np.float64)
        self.m = np.zeros(len(_M), dtype=np.int64)
        self.act = np.zeros((n, env.nvec.size), dtype=np.int64)
        self.u = np.zeros(2 * r * n + f)
        self.noise = np.zeros(r * n)
        self.obs = np.zeros((n, env.obs_dim), dtype=np.float32)
        self.mask = np.zeros((n, int(env._offsets[-1])), dtype=np.int8)
        self.rank = np.zeros(r, dtype=np.int64)
        self._rank_view = self.rank[:0]
        m, e = n + 2, r * n
        const = {
            "SPEED_TABLE": env._speed_table,
            "MOVE_TABLE": env._move_table,
            "ROT_TABLE": env._rot_table,
            "JAM_POWERS": env._jam_powers,
            "SIGNAL_UNIT": env._signal_unit.reshape(-1),
            "TABLE_DB": env._table_db,
            "TABLE_PD": env._table_pd,
            "OFFSETS": env._offsets.astype(np.int64),
            "DIRS": _DIRECTIONS.reshape(-1),
        }
        self._const = {name: np.ascontiguousarray(value) for name, value in const.items()}
        width = max(k, e, r)
        scratch = {
            "W_PD": np.zeros(r * m),
            "W_RT": np.zeros(r * m * 2),
            "W_DT": np.zeros(r * m),
            "W_ACTIVE": np.zeros(n, dtype=np.int64),
            "W_EV": np.zeros(2 * e, dtype=np.int64),
            "W_OBSP": np.zeros(2 * e),
            "W_OBSU": np.zeros(2 * e),
            "W_NFIX": np.zeros(e, dtype=np.int64),
            "W_SX": np.zeros(e),
            "W_SY": np.zeros(e),
            "W_USED": np.zeros(e, dtype=np.uint8),
            "W_OK": np.zeros(e * k, dtype=np.uint8),
            "W_ROWX": np.zeros(width),
            "W_ROWY": np.zeros(width),
            "W_BIN": np.zeros(3 * r),
            "W_VALID": np.zeros(n, dtype=np.uint8),
            "W_KILLED": np.zeros(n, dtype=np.uint8),
            "W_PER": np.zeros(n),
            "W_HOLD": np.zeros(n),
        }
        self._scratch = scratch
        self._buffers: dict[str, np.ndarray] = {}
        self._bound: list[tuple[str, np.ndarray]] = []
        self._env = env
        self._table: np.ndarray | None = None
        self._arg: ctypes.c_void_p | None = None

    def _build_table(self) -> None:
        """The address table ``P`` (once the state buffers exist)."""
        io = {"KD": self.kd, "KI": self.ki, "S": self.s, "SD": self.sd, "M": self.m, "ACT": self.act, "U": self.u}
        io.update(NOISE_IN=self.noise, OBS=self.obs, MASK=self.mask, RANK=self.rank)
        arrays = {name.upper().lstrip("_"): buf for name, buf in self._buffers.items()}
        arrays.update(self._const)
        arrays.update(io)
        arrays.update(self._scratch)
        for name, a in arrays.items():
            assert a.flags.c_contiguous, name
        self._keep = arrays  # the table holds raw addresses: keep the arrays alive
        self._table = np.array([arrays[name].ctypes.data for name in _POINTERS], dtype=np.int64)
        self._arg = ctypes.c_void_p(self._table.ctypes.data)

    def bind(self) -> None:
        """Take over the env's state after its (numpy) ``reset``: copy every state array into this object's buffers,
        point the env's attributes at them, load the scalars and make ``env._m`` a view of the counters."""
        env = self._env
        if not self._buffers:
            for name, dtype in _STATE.items():
                self._buffers[name] = np.zeros(np.shape(getattr(env, name)), dtype=dtype)
            self._bound = list(self._buffers.items())
            self._build_table()
        for name, buf in self._bound:
            np.copyto(buf, getattr(env, name))
            setattr(env, name, buf)
        s = self.s
        s[:] = 0
        s[_S.index("T")] = env.t
        s[_S.index("POINT_SAFE")] = env.point_safe
        s[_S.index("SAFE_STREAK")] = env.safe_streak
        s[_S.index("MAX_STREAK")] = env.max_streak
        s[_S.index("PHASE")] = env.bomber_phase
        s[_S.index("ALL_ALIVE")] = env._all_alive
        s[_S.index("ANY_ALIVE")] = env._any_alive
        s[_S.index("ANY_JAM")] = env._any_jamming
        s[_S.index("RELOADING")] = env._reloading
        s[_S.index("AT_EDGE")] = env._at_edge
        counters = env._m
        self.m[:] = [counters[name] for name in _M]
        self.sd[:] = 0.0
        self.sd[0] = counters["jam_effect_sum"]
        env._m = Counters(self.m, self.sd)
        self._rank_view = self.rank[:0]
        self._adopt_ranking()

    def _adopt_ranking(self) -> None:
        env = self._env
        order = env.rank_order
        if order is not self._rank_view:
            k = len(order)
            self.rank[:k] = order
            self._rank_view = self.rank[:k]
            env.rank_order = self._rank_view
            self.s[_S.index("NRANK")] = k

    def adopt(self) -> None:
        """Copy back any state array that numpy code rebound (``_update_ranking``) into the buffers."""
        env = self._env
        for name, buf in self._bound:
            value = getattr(env, name)
            if value is not buf:
                np.copyto(buf, value)
                setattr(env, name, buf)
        self._adopt_ranking()

    def share(self, act: np.ndarray, obs: np.ndarray, mask: np.ndarray, s: np.ndarray, sd: np.ndarray) -> None:
        """Use the given arrays as this step's actions, observations, masks, scalars and float scalars: views of the
        batch arrays of :class:`envs.escort.vec_env.EscortVecEnv`, which steps many envs in one C call.

        :param act: ``(n, len(nvec))`` int64
        :param obs: ``(n, obs_dim)`` float32
        :param mask: ``(n, sum(nvec))`` int8
        :param s: the int scalars (``len(_S)``, int64)
        :param sd: the float scalars (``len(_SD)``, float64)
        :raises RuntimeError: after the first ``reset`` (the address table is built then)
        """
        if self._table is not None:
            raise RuntimeError("FastStep.share() must be called before the env's first reset")
        for name, new in (("act", act), ("obs", obs), ("mask", mask), ("s", s), ("sd", sd)):
            old = getattr(self, name)
            if new.shape != old.shape or new.dtype != old.dtype or not new.flags.c_contiguous:
                raise ValueError(f"{name}: need a C-contiguous {old.dtype} array of shape {old.shape}")
            new[...] = old
            setattr(self, name, new)

    @property
    def table_address(self) -> int:
        """The address of the table ``P`` that the C functions take (valid after the env's first ``reset``)."""
        if self._table is None:
            raise RuntimeError("the table is built by the env's first reset")
        return int(self._table.ctypes.data)

    def draw(self) -> None:
        """The step's uniforms, from the env's own generator (before C phase 0)."""
        self._env.np_random.random(out=self.u)

    def draw_noise(self, e: int) -> None:
        """The ``e`` bearing noises of the step's captures, from the env's own generator (before C phase 1).

        :param e: the number of captures (C phase 0's return value)
        """
        self.noise[:e] = self._env.np_random.normal(0.0, self._env._bearing_noise, e)

    def finish_ranking(self) -> None:
        """When C phase 1 returned 1 (a radar joins the threat ranking): the ranking in numpy, then C phase 2."""
        self._env._update_ranking()
        self.adopt()
        self._fn(self._arg, 2)

    def step(self, act: np.ndarray) -> tuple[float, bool, bool]:
        """The step after the action checks: draws, C calls, the ranking update if any, the scalars back to the env.

        :param act: the checked ``(n, len(nvec))`` int64 actions
        :return: the team reward, terminated, truncated
        """
        env = self._env
        fn, arg = self._fn, self._arg
        self.act[...] = act
        rng = env.np_random
        rng.random(out=self.u)
        e = fn(arg, 0)
        if e:
            self.noise[:e] = rng.normal(0.0, env._bearing_noise, e)
        if fn(arg, 1):
            env._update_ranking()
            self.adopt()
            fn(arg, 2)
        return self.sync()

    def sync(self) -> tuple[float, bool, bool]:
        """Copy the scalars of the last step from C's arrays back to the env (``t``, ``point_safe``, ...).

        :return: the team reward, terminated, truncated of the last step
        """
        env = self._env
        (
            env.t,
            point_safe,
            env.safe_streak,
            env.max_streak,
            env.bomber_phase,
            all_alive,
            any_alive,
            any_jam,
            reloading,
            at_edge,
            _,
            _,
            terminated,
            truncated,
            *_,
        ) = self.s.tolist()
        env.point_safe = point_safe == 1
        env._all_alive = all_alive == 1
        env._any_alive = any_alive == 1
        env._any_jamming = any_jam == 1
        env._reloading = reloading == 1
        env._at_edge = at_edge == 1
        return reward.team_reward(self.sd[SD_TERMS], env._reward_weights), terminated == 1, truncated == 1
