"""The optional compiled kernel of the vector env (``FlexArmVectorEnv(backend="compiled")``).

``_kernel.c`` (built by ``setup.py`` at install time when a C compiler is present) steps N arms
by one sensor sample in one call: the drive, RK4, the sensors and the env's checks, then the
reward and the observations. It transcribes the reference Python kernels of
:mod:`flexarm_env.dynamics`, :mod:`flexarm_env.sensors` and :func:`flexarm_env.task.reward`
operation by operation; ``tests/test_compiled.py`` holds it to them. On x86-64 Linux it calls
glibc's vector math (libmvec) for ``cos`` and ``tanh``, whose last bits may differ from numpy's.

This module only loads the library and lays the batch out for it (:class:`Kernel`); the
vector env owns the arrays.
"""

from __future__ import annotations

import ctypes
import importlib.machinery
from pathlib import Path
from typing import Any

import numpy as np

from flexarm_env.params import LinkParams, MotorParams, SensorParams

#: Must equal FLEXARM_KERNEL_VERSION in _kernel.c; a library built from another version is refused.
KERNEL_VERSION = 6
_LIBRARY: ctypes.CDLL | None = None
_ERROR: str | None = None

_DOUBLES = (
    "dt stiffness damping gravity length length2 inertia viscous coulomb coulomb_velocity torque_limit kp kd ki "
    "encoder_resolution torque_lsb torque_full_scale rate_alpha offset_limit offset_step strain_limit noise_std "
    "w_tracking w_vibration w_effort tracking_scale vibration_scale"
).split()
_P = ctypes.c_void_p
#: The per-arm float64 arrays (n,) that :meth:`Kernel.bind` points the kernel at, besides ``x`` (4, n).
ARM_FLOATS = ("mass", "integral", "motor_torque", "theta_read", "rate", "torque_read", "bias", "gripper", "offset")
#: Entries of the env's observation, and those the kernel computes (all but ``torque_fresh``, the last).
OBS_SIZE = 7
KERNEL_OBS_SIZE = 6
#: The rows of :attr:`Kernel.info`: the float values of the env's info (s, kg, rad, rad/s, rad, N·m, N·m).
INFO_ROWS = ("time", "payload", "theta_t", "theta_t_dot", "theta_m_true", "torque_true", "motor_torque")


class _Batch(ctypes.Structure):
    """Mirror of ``Batch`` in ``_kernel.c``, field for field."""

    _fields_ = (
        [(name, ctypes.c_int64) for name in ("n", "substeps", "mode", "quantize")]
        + [(name, ctypes.c_double) for name in _DOUBLES]
        + [("obs_low", ctypes.c_double * KERNEL_OBS_SIZE), ("obs_high", ctypes.c_double * KERNEL_OBS_SIZE)]
        + [(name, _P) for name in ("x", "mass", "integral", "motor_torque", "theta_read", "rate", "torque_read")]
        + [(name, _P) for name in ("bias", "gripper", "ref")]
        + [("ref_len", ctypes.c_int64)]
        + [(name, _P) for name in ("base", "step", "noise", "noise_offset", "cursor")]
        + [("noise_advance", ctypes.c_int64), ("scratch", _P), ("info", _P)]
        + [("stage", _P), ("stage_len", ctypes.c_int64), ("stage_base", _P), ("offset", _P)]
    )


def _library_path() -> Path | None:
    here = Path(__file__).with_name("_kernel")
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        path = here.with_name(here.name + suffix)
        if path.exists():
            return path
    return None


def load() -> ctypes.CDLL | None:
    """The compiled kernel's library, or None if it was not built (see :func:`unavailable_reason`)."""
    global _LIBRARY, _ERROR
    if _LIBRARY is None and _ERROR is None:
        path = _library_path()
        if path is None:
            _ERROR = (
                "flexarm_env/_kernel was not built: reinstall flexarm with a C compiler present "
                "(pip install -e .) or use backend='numpy'"
            )
            return None
        try:
            library = ctypes.CDLL(str(path))
            library.flexarm_kernel_version.restype = library.flexarm_batch_size.restype = ctypes.c_int64
            built = (library.flexarm_kernel_version(), library.flexarm_batch_size())
        except (OSError, AttributeError) as error:
            _ERROR = f"cannot load {path}: {error}"
            return None
        if built != (KERNEL_VERSION, ctypes.sizeof(_Batch)):
            _ERROR = (
                f"{path} was built from another version of _kernel.c (version, batch size {built}, expected "
                f"{(KERNEL_VERSION, ctypes.sizeof(_Batch))}): reinstall flexarm (pip install -e .)"
            )
            return None
        library.flexarm_start.argtypes = [ctypes.POINTER(_Batch), _P, _P, _P, _P]
        library.flexarm_start.restype = ctypes.c_int64
        library.flexarm_advance.argtypes = [ctypes.POINTER(_Batch), _P, _P, _P, _P]
        library.flexarm_advance.restype = ctypes.c_int64
        library.flexarm_finish.argtypes = [ctypes.POINTER(_Batch), _P, _P, _P]
        library.flexarm_finish.restype = None
        library.flexarm_step.argtypes = [ctypes.POINTER(_Batch), _P, _P, _P, _P, _P, _P]
        library.flexarm_step.restype = ctypes.c_int64
        library.flexarm_tanh.argtypes = [ctypes.c_int64, _P, _P]
        library.flexarm_tanh.restype = None
        _LIBRARY = library
    return _LIBRARY


def available() -> bool:
    """True if the compiled kernel is built and loads."""
    return load() is not None


def unavailable_reason() -> str | None:
    """Why :func:`load` returns None (None when the kernel is available)."""
    load()
    return _ERROR


def _pointer(array: np.ndarray, dtype: Any, name: str) -> int:
    if array.dtype != dtype or not array.flags.c_contiguous:
        raise ValueError(f"kernel array {name!r} must be C-contiguous {np.dtype(dtype)}, got {array.dtype}")
    return array.ctypes.data


class Kernel:
    """The compiled step of N arms with fixed parameters; the arrays are bound by :meth:`bind`.

    Parameters
    ----------
    n : int
        Number of arms.
    mode : {"servo", "torque", "ideal"}
        The env's drive: the servo PID on the reference plus the action's offset, the action as
        a torque command, or the ideal motor on the reference plus the offset (its path at the
        RK4 stage times bound as ``stage``, :func:`flexarm_env.episode.stage_table`).
    substeps : int
        RK4 steps per sensor sample.
    link, motor, sensors : LinkParams, MotorParams, SensorParams
    offset_limit, offset_rate, strain_limit : float
        Largest offset command (rad), its rate limit (rad/s, inf for none) and the strain limit
        (N·m) of the env.
    reward_weights : RewardParams
    obs_low, obs_high : ndarray, shape (7,)
        Bounds of the observation. The kernel computes its first six entries; the seventh,
        ``torque_fresh``, is 1 in every row (the paper tier's gauge never drops out).
    """

    def __init__(
        self,
        n: int,
        mode: str,
        substeps: int,
        link: LinkParams,
        motor: MotorParams,
        sensors: SensorParams,
        offset_limit: float,
        offset_rate: float,
        strain_limit: float,
        reward_weights: Any,
        obs_low: np.ndarray,
        obs_high: np.ndarray,
    ) -> None:
        self._args = (
            n,
            mode,
            substeps,
            link,
            motor,
            sensors,
            offset_limit,
            offset_rate,
            strain_limit,
            reward_weights,
            obs_low,
            obs_high,
        )
        modes = {"servo": 0, "torque": 1, "ideal": 2}
        if mode not in modes:
            raise ValueError(f"mode must be one of {sorted(modes)}, got {mode!r}")
        library = load()
        if library is None:
            raise RuntimeError(f"backend='compiled' is not available: {unavailable_reason()}")
        self._library = library
        b = _Batch()
        b.n, b.substeps, b.mode, b.quantize = n, substeps, modes[mode], int(sensors.quantize)
        values = {
            "dt": sensors.dt,
            "stiffness": link.stiffness,
            "damping": link.damping,
            "gravity": link.gravity,
            "length": link.length,
            "length2": link.length**2,
            "inertia": motor.inertia,
            "viscous": motor.viscous,
            "coulomb": motor.coulomb,
            "coulomb_velocity": motor.coulomb_velocity,
            "torque_limit": motor.torque_limit,
            "kp": motor.kp,
            "kd": motor.kd,
            "ki": motor.ki,
            "encoder_resolution": sensors.encoder_resolution,
            "torque_lsb": sensors.torque_lsb,
            "torque_full_scale": sensors.torque_full_scale,
            "rate_alpha": sensors.dt / (sensors.rate_filter_tau + sensors.dt),
            "offset_limit": offset_limit,
            "offset_step": offset_rate * sensors.dt,
            "strain_limit": strain_limit,
            "noise_std": sensors.torque_noise_std,
            "w_tracking": reward_weights.tracking,
            "w_vibration": reward_weights.vibration,
            "w_effort": reward_weights.effort,
            "tracking_scale": reward_weights.tracking_scale,
            "vibration_scale": reward_weights.vibration_scale,
        }
        for name in _DOUBLES:
            setattr(b, name, float(values[name]))
        if np.shape(obs_low) != (OBS_SIZE,) or np.shape(obs_high) != (OBS_SIZE,):
            raise ValueError(f"obs_low and obs_high must have shape ({OBS_SIZE},), got {np.shape(obs_low)}")
        b.obs_low[:] = [float(v) for v in obs_low[:KERNEL_OBS_SIZE]]
        b.obs_high[:] = [float(v) for v in obs_high[:KERNEL_OBS_SIZE]]
        self._batch = b
        self._ref = ctypes.byref(b)
        self._bound: tuple[np.ndarray, ...] = ()
        # Scratch arrays, allocated once so that their addresses are looked up once.
        self.action = np.zeros(n)
        self.nonfinite = np.zeros(n, dtype=bool)
        self.strained = np.zeros(n, dtype=bool)
        self.obs = np.zeros((n, KERNEL_OBS_SIZE), dtype=np.float32)
        self.reward = np.zeros(n)
        self._action_p, self._nonfinite_p, self._strained_p = (
            self.action.ctypes.data,
            self.nonfinite.ctypes.data,
            self.strained.ctypes.data,
        )
        self._obs_p, self._reward_p = self.obs.ctypes.data, self.reward.ctypes.data
        self._scratch = np.zeros((6, n), dtype=np.float32)
        b.scratch = self._scratch.ctypes.data
        self.given = np.zeros(n)
        self._given_p = self.given.ctypes.data
        self.info = np.zeros((len(INFO_ROWS), n))
        b.info = self.info.ctypes.data

    def __getstate__(self) -> dict[str, Any]:
        # The library and the C struct hold addresses: pickle the arguments and rebuild from them.
        return {"args": self._args}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(*state["args"])  # type: ignore[misc]

    def bind(self, arrays: dict[str, np.ndarray], noise: np.ndarray | None, noise_offset: np.ndarray) -> None:
        """Point the kernel at the env's arrays (kept alive here until the next bind).

        ``arrays`` maps ``x`` (4, n), ``mass``, ``integral``, ``motor_torque``, ``theta_read``,
        ``rate``, ``torque_read``, ``bias``, ``gripper``, ``offset`` (float64, n), ``ref`` (3, length),
        ``base``, ``step``, ``cursor`` (int64, n), and for the ideal motor ``stage`` (3, length)
        and ``stage_base`` (int64, n). ``noise`` is the flat block of standard normals (None without
        noise); sample ``i`` reads ``noise_std * noise[noise_offset[i] + cursor[i]]``.
        """
        n = self._batch.n
        shapes = {"x": (4, n), **{name: (n,) for name in (*ARM_FLOATS, "base", "step", "cursor")}}
        for name, shape in shapes.items():  # check everything before changing anything
            if arrays[name].shape != shape:
                raise ValueError(f"kernel array {name!r} must have shape {shape}, got {arrays[name].shape}")
        if self._batch.mode == 2:
            if arrays.get("stage_base") is None or arrays["stage_base"].shape != (n,):
                raise ValueError(f"the ideal motor's kernel array 'stage_base' must have shape ({n},)")
            tables: tuple[str, ...] = ("ref", "stage")
        else:
            arrays = {**arrays, "stage": np.zeros((3, 1)), "stage_base": np.zeros(n, dtype=np.int64)}
            tables = ("ref",)
        for name in tables:
            table = arrays.get(name)
            if table is None or table.ndim != 2 or table.shape[0] != 3:
                got = None if table is None else table.shape
                raise ValueError(f"kernel array {name!r} must have 3 rows, got {got}")
        if noise is None:  # one 0.0 read at index 0 by every arm: offsets and cursors of its own, all 0
            noise, noise_offset, advance = np.zeros(1), np.zeros(n, dtype=np.int64), 0
            arrays = {**arrays, "cursor": np.zeros(n, dtype=np.int64)}
        else:
            advance = 1
        pointers = {name: _pointer(arrays[name], np.float64, name) for name in ("x", *ARM_FLOATS, "ref", "stage")}
        pointers.update(
            {name: _pointer(arrays[name], np.int64, name) for name in ("base", "step", "cursor", "stage_base")}
        )
        pointers.update(
            noise=_pointer(noise, np.float64, "noise"), noise_offset=_pointer(noise_offset, np.int64, "noise_offset")
        )
        b = self._batch
        for name, pointer in pointers.items():
            setattr(b, name, pointer)
        b.ref_len, b.stage_len, b.noise_advance = arrays["ref"].shape[1], arrays["stage"].shape[1], advance
        kept = (noise, noise_offset)
        self._bound = (*arrays.values(), *kept)

    def start(self, action: np.ndarray) -> bool:
        """Begin an env step with ``action`` (n,): clip it into :attr:`action` and clear the flags.

        Returns False, and changes nothing, if an action is NaN or infinite.
        """
        self.given[:] = action
        bad = self._library.flexarm_start(self._ref, self._given_p, self._action_p, self._nonfinite_p, self._strained_p)
        return bad == 0

    def advance(self, live: np.ndarray | None) -> int:
        """One sensor sample of all arms, or of those where ``live`` (bool, n) is True.

        Or-s into :attr:`nonfinite` and :attr:`strained` the arms whose state became
        non-finite or passed the strain limit, and returns how many arms carry either flag.
        """
        return self._library.flexarm_advance(
            self._ref,
            self._action_p,
            None if live is None else live.ctypes.data,
            self._nonfinite_p,
            self._strained_p,
        )

    def step(self, action: np.ndarray) -> int:
        """:meth:`start`, :meth:`advance` of every arm and the kernel's part of :meth:`finish` in one call.

        Returns -1, and changes nothing, if an action is not finite; else the number of flagged
        arms. The outputs are then read with :meth:`outputs`.
        """
        self.given[:] = action
        return self._library.flexarm_step(
            self._ref, self._given_p, self._action_p, self._nonfinite_p, self._strained_p, self._obs_p, self._reward_p
        )

    def outputs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The observations (n, 7), rewards and info values of the last :meth:`finish` or :meth:`step`, new arrays.

        The observations are the kernel's six columns and ``torque_fresh``, 1.
        """
        obs = np.empty((self._batch.n, OBS_SIZE), dtype=np.float32)
        obs[:, :KERNEL_OBS_SIZE] = self.obs
        obs[:, KERNEL_OBS_SIZE] = 1.0
        return obs, self.reward.copy(), self.info.copy()

    def finish(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The float32 observations (n, 7), rewards (n,) and info values (:data:`INFO_ROWS`, n), new arrays."""
        self._library.flexarm_finish(self._ref, self._action_p, self._obs_p, self._reward_p)
        return self.outputs()

    def tanh(self, z: np.ndarray) -> np.ndarray:
        """The kernel's ``tanh`` (from libmvec's ``expm1``) of a float64 array, for the tests."""
        z = np.ascontiguousarray(z, dtype=np.float64)
        out = np.empty_like(z)
        self._library.flexarm_tanh(z.size, z.ctypes.data, out.ctypes.data)
        return out
