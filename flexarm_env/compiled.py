"""The optional compiled kernel of the vector env (``FlexArmVectorEnv(backend="compiled")``).

``_kernel.c`` (built by ``setup.py`` at install time when a C compiler is present) steps N arms
by one sensor sample in one call: the drive, RK4, the sensors and the env's checks, then the
reward and the observations, on every tier. It transcribes the reference Python kernels
operation by operation: :mod:`flexarm_env.dynamics` (the paper's lumped plant),
:mod:`flexarm_env.beam` (the beam with mass and the gear with backlash),
:mod:`flexarm_env.sensors` (the paper's gauge channel, and the rig's with drift, mains, low-pass,
delay and the ``hard`` tier's faults) and :func:`flexarm_env.task.reward`;
``tests/test_compiled.py`` holds it to them on every tier. Its ``cos``, ``sin`` and ``tanh`` are
:mod:`flexarm_env.elementary`'s, which the reference kernels call too (``_elementary.h``: the same
IEEE operations in the same order, vectorized), and the sensors' mains sine is glibc's ``sin``,
numpy's own: both plants agree with numpy bit for bit.

This module only loads the library and lays the batch out for it (:class:`Kernel`); the
vector env owns the arrays. It also measures the distance to the limit that ``flexarm perf``
prints: :func:`count_flops` runs an env's steps through the kernel's counting build
(``_kernel_count.cpp``: ``_kernel.c`` compiled as C++ with every double counting its operations,
``_flops.h``), and :func:`fma_peak` times a fused multiply-add loop of the kernel's library for
the machine's peak on one core.
"""

from __future__ import annotations

import contextlib
import ctypes
import importlib.machinery
import math
from collections.abc import Iterator
from pathlib import Path
from time import perf_counter
from typing import Any

import numpy as np

from flexarm_env.params import MAX_MODES, LinkParams, MotorParams, SensorParams

#: Must equal FLEXARM_KERNEL_VERSION in _kernel.c; a library built from another version is refused.
KERNEL_VERSION = 15
#: The functions of flexarm_elementary, in the order of its argument ``which``.
ELEMENTARY = ("sin", "cos", "expm1", "tanh")
_LIBRARY: ctypes.CDLL | None = None
_ERROR: str | None = None
_COUNTING: ctypes.CDLL | None = None
_COUNTING_ERROR: str | None = None
#: The counting build's counters that are floating-point operations, with their weights (an fma is 2).
FLOP_WEIGHTS = {"add": 1, "sub": 1, "mul": 1, "div": 1, "fma": 2}

_DOUBLES = (
    "dt stiffness damping gravity length length2 inertia viscous coulomb coulomb_velocity torque_limit kp kd ki "
    "encoder_resolution torque_lsb torque_full_scale rate_alpha offset_limit offset_step strain_limit noise_std "
    "w_tracking w_vibration w_effort tracking_scale vibration_scale"
).split()
_P = ctypes.c_void_p
#: The beam's constant arrays in the batch: ``positions`` (int64), then float64 ones of
#: :class:`~flexarm_env.beam.BeamModel`.
_BEAM_ARRAYS = (
    "positions",
    "stiffness_matrix",
    "damping_vector",
    "gravity_scaled",
    "mean_vector",
    "base_column",
    "inertia_rows",
    "mean",
)
#: The per-arm float64 arrays (n,) that :meth:`Kernel.bind` points the kernel at, besides ``x`` (4, n).
ARM_FLOATS = ("mass", "integral", "motor_torque", "theta_read", "rate", "torque_read", "bias", "gripper", "offset")
#: Entries of the env's observation, all computed by the kernel.
OBS_SIZE = 7
KERNEL_OBS_SIZE = 7
#: The rig channel's per-arm arrays (attributes of :class:`~flexarm_env.sensors.TorqueChannel`) the kernel
#: reads and updates in place: float64 (n,), ``history`` (n, ring), the two int64 fault windows (n,).
CHANNEL_FLOATS = ("drift", "filtered", "last", "held", "fresh", "stuck", "amplitude", "phase")
CHANNEL_INTS = ("stuck_until", "dropout_until")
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
        + [(name, ctypes.c_int64) for name in ("plant", "n_state", "dofs", "backlash", "base_row", "mode_row")]
        + [(name, _P) for name in _BEAM_ARRAYS]
        + [(name, ctypes.c_double) for name in ("mbgl", "ml2", "half_backlash", "gear_stiffness", "gear_damping")]
        + [(name, _P) for name in ("tip", "inverse", "gamma")]
        + [(name, ctypes.c_int64) for name in ("channel", "noise_width", "faults", "ring", "lag")]
        + [(name, ctypes.c_double) for name in ("alpha", "frac", "omega", "drift_scale")]
        + [(name, _P) for name in ("drift", "filtered", "history", "last", "held", "fresh", "stuck")]
        + [(name, _P) for name in ("amplitude", "phase", "stuck_until", "dropout_until")]
    )


def _library_path(name: str = "_kernel") -> Path | None:
    here = Path(__file__).with_name(name)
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
        library, _ERROR = _open(path)
        if library is None:
            return None
        library.flexarm_tanh.argtypes = [ctypes.c_int64, _P, _P]
        library.flexarm_tanh.restype = None
        library.flexarm_elementary.argtypes = [ctypes.c_int64, ctypes.c_int64, _P, _P]
        library.flexarm_elementary.restype = None
        library.flexarm_fma_loop.argtypes = [ctypes.c_int64, ctypes.c_double, ctypes.c_double, _P]
        library.flexarm_fma_loop.restype = ctypes.c_double
        _LIBRARY = library
    return _LIBRARY


def _open(path: Path) -> tuple[ctypes.CDLL | None, str | None]:
    """The library at ``path`` with its step entry points typed, if it was built from this version of
    ``_kernel.c``; else None and the reason."""
    try:
        library = ctypes.CDLL(str(path))
        library.flexarm_kernel_version.restype = library.flexarm_batch_size.restype = ctypes.c_int64
        built = (library.flexarm_kernel_version(), library.flexarm_batch_size())
        _set_step_types(library)
    except (OSError, AttributeError) as error:
        return None, f"cannot load {path}: {error}"
    if built != (KERNEL_VERSION, ctypes.sizeof(_Batch)):
        return None, (
            f"{path} was built from another version of _kernel.c (version, batch size {built}, expected "
            f"{(KERNEL_VERSION, ctypes.sizeof(_Batch))}): reinstall flexarm (pip install -e .)"
        )
    return library, None


def _set_step_types(library: ctypes.CDLL) -> None:
    """The argument and result types of the step entry points, in the kernel and in its counting build."""
    for name in ("flexarm_start", "flexarm_advance", "flexarm_finish"):
        getattr(library, name).argtypes = [ctypes.POINTER(_Batch), _P, _P, _P, _P]
    library.flexarm_start.restype = library.flexarm_advance.restype = ctypes.c_int64
    library.flexarm_finish.restype = None
    library.flexarm_step.argtypes = [
        ctypes.POINTER(_Batch),
        *[_P] * 9,
        ctypes.c_int64,
        ctypes.c_double,
        _P,
        _P,
        _P,
        ctypes.c_int64,
        _P,
    ]
    library.flexarm_step.restype = ctypes.c_int64
    library.flexarm_advance_run.argtypes = [ctypes.POINTER(_Batch), _P, _P, _P, ctypes.c_int64, _P]
    library.flexarm_advance_run.restype = ctypes.c_int64
    library.flexarm_reset.argtypes = [ctypes.POINTER(_Batch), _P, ctypes.c_int64, _P, ctypes.c_int64, ctypes.c_double]
    library.flexarm_reset.restype = None


def load_counting() -> ctypes.CDLL | None:
    """The kernel's counting build (``_kernel_count``), or None if it was not built (see :func:`counting_reason`)."""
    global _COUNTING, _COUNTING_ERROR
    if _COUNTING is None and _COUNTING_ERROR is None:
        path = _library_path("_kernel_count")
        if path is None:
            _COUNTING_ERROR = (
                "flexarm_env/_kernel_count (the kernel's counting build) was not built: reinstall flexarm with a "
                "C++ compiler present (pip install -e .)"
            )
            return None
        library, _COUNTING_ERROR = _open(path)
        if library is None:
            return None
        try:
            library.flexarm_flop_names.restype = ctypes.c_char_p
            library.flexarm_flop_counts.argtypes = [_P, ctypes.c_int64]
            library.flexarm_flop_counts.restype = None
        except AttributeError as error:
            _COUNTING_ERROR = f"cannot load {path}: {error}"
            return None
        _COUNTING = library
    return _COUNTING


def counting_reason() -> str | None:
    """Why :func:`load_counting` returns None (None when the counting build is available)."""
    load_counting()
    return _COUNTING_ERROR


def fma_peak(seconds: float = 0.2, repeats: int = 5) -> float:
    """The machine's measured peak for one core (GFLOP/s): the best of ``repeats`` timed runs of a fused
    multiply-add loop of the kernel's library, about ``seconds`` in all.

    The loop (``flexarm_fma_loop`` in ``_kernel.c``) runs 12 independent FMA chains, 4 doubles wide with
    AVX2 and FMA (x86-64), scalar elsewhere; an FMA counts as 2 floating-point operations.
    """
    if not (math.isfinite(seconds) and seconds > 0) or repeats < 1:
        raise ValueError(f"seconds must be finite and > 0 and repeats >= 1, got {seconds!r}, {repeats!r}")
    library = load()
    if library is None:
        raise RuntimeError(f"the compiled kernel is not available: {unavailable_reason()}")
    flops = ctypes.c_int64()

    def run(iterations: int) -> float:
        t0 = perf_counter()
        library.flexarm_fma_loop(iterations, 0.999999, 1e-6, ctypes.byref(flops))
        return perf_counter() - t0

    iterations = 1000
    while (elapsed := run(iterations)) < 0.02 * seconds and iterations < 1 << 40:
        iterations *= 2
    iterations = max(1, int(iterations * seconds / repeats / max(elapsed, 1e-9)))
    best = min(run(iterations) for _ in range(repeats))
    return flops.value / best / 1e9


def fma_lanes() -> int:
    """The doubles each chain of :func:`fma_peak`'s loop is wide on this machine: 4 (AVX2 and FMA) or 1."""
    library = load()
    if library is None:
        raise RuntimeError(f"the compiled kernel is not available: {unavailable_reason()}")
    flops = ctypes.c_int64()
    library.flexarm_fma_loop(1, 1.0, 0.0, ctypes.byref(flops))
    return flops.value // (2 * 12)


def count_flops(env: Any, steps: int = 16) -> dict[str, float]:
    """The operations of one arm-step of ``env``'s compiled kernel, counted by the kernel's counting build.

    Takes ``steps`` zero-action steps of ``env`` (a :class:`~flexarm_env.vector_env.FlexArmVectorEnv` on the
    compiled backend, reset before), its kernel's calls going to the counting build of ``_kernel.c``, and
    divides each counter by the arm-steps (``num_envs × steps × frame_skip``): one sensor sample of one arm
    with its share of the env step's reward and observation. Returns the counters of ``_flops.h`` (``add``,
    ``sub``, ``mul``, ``div``, ``fma``; the calls ``sqrt``, ``cos``, ``sin``, ``expm1``, ``tanh``; ``neg``,
    ``cmp``, ``fabs``, ``copysign``, ``floor``) and ``flops``, the floating-point operations
    (:data:`FLOP_WEIGHTS`: add, sub, mul, div, and an fma as 2). The env's state advances by those steps.
    """
    import numpy as np

    kernel = getattr(env, "kernel", None)
    if kernel is None:
        raise ValueError("count_flops needs an env on the compiled backend (env.kernel is None)")
    if steps < 1:
        raise ValueError(f"steps must be a whole number >= 1, got {steps!r}")
    action = np.zeros((env.num_envs, 1), dtype=np.float32)
    with kernel.counting() as counts:
        for _ in range(steps):
            env.step(action)
    arm_steps = env.num_envs * steps * env.frame_skip
    per = {name: value / arm_steps for name, value in counts.items()}
    per["flops"] = sum(weight * per[name] for name, weight in FLOP_WEIGHTS.items())
    return per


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
        Bounds of the observation.
    model : BeamModel, optional
        The beam-and-gear plant (:class:`flexarm_env.plant.BeamPlant`'s ``model``); None for the
        lumped plant of :mod:`flexarm_env.dynamics`. Its matrices are the kernel's constants.
    channel : TorqueChannel, optional
        The rig's strain-gauge channel, whose filter, delay, mains, drift and faults the kernel
        runs on the channel's own arrays; None for the paper's channel.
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
        model: Any = None,
        channel: Any = None,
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
            model,
            channel,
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
        b.obs_low[:] = [float(v) for v in obs_low]
        b.obs_high[:] = [float(v) for v in obs_high]
        self._constants = self._set_plant(b, model, link, motor)
        self._set_channel(b, channel)
        self.n_state = int(b.n_state)
        self.rig_channel = channel is not None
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
        self._run_flagged = np.zeros(1, dtype=np.int64)
        self._run_flagged_p = self._run_flagged.ctypes.data
        self._scratch = np.zeros((KERNEL_OBS_SIZE, n), dtype=np.float32)
        b.scratch = self._scratch.ctypes.data
        self.given = np.zeros(n)
        self._given_p = self.given.ctypes.data
        self.info = np.zeros((len(INFO_ROWS), n))
        b.info = self.info.ctypes.data
        self._fresh = np.ones(n)  # the paper channel's torque_fresh: always 1
        self._reset_index = np.zeros(n, dtype=np.int64)  # reset's arms and template, copied here
        self._template = np.zeros(self.n_state + 6 + (MAX_MODES + 1) ** 2)  # the most dofs: FLEXARM_MAX_DOFS
        self._reset_index_p, self._template_p = self._reset_index.ctypes.data, self._template.ctypes.data
        self._live = np.zeros(n, dtype=bool)  # step's live arms, copied here
        self._live_p = self._live.ctypes.data
        self._resetting = np.zeros(n, dtype=bool)  # step's arms to reset, and their template, copied here
        self._start = np.zeros_like(self._template)
        self._resetting_p, self._start_p = self._resetting.ctypes.data, self._start.ctypes.data
        self._start_of: np.ndarray | None = None  # the template in _start
        #: :meth:`step`'s episode ends: the arms truncated, and [how many, the fewest samples any arm has left].
        self.truncated = np.zeros(n, dtype=bool)
        self.ends = np.zeros(2, dtype=np.int64)
        self._truncated_p, self._ends_p = self.truncated.ctypes.data, self.ends.ctypes.data
        self._n_steps_p = 0  # the env's n_steps (bind)
        self._running = np.zeros(n, dtype=bool)  # step's arms still running after a sample that flags or ends one
        self._running_p = self._running.ctypes.data

    @staticmethod
    def _set_plant(b: _Batch, model: Any, link: LinkParams, motor: MotorParams) -> tuple[np.ndarray, ...]:
        """The plant's constants in the batch; returns the arrays it points at (to keep alive)."""
        if model is None:
            b.plant, b.n_state, b.dofs, b.backlash, b.base_row, b.mode_row = 0, 4, 2, 0, 0, 4
            return ()
        dofs = int(model.dofs)
        mbgl = link.beam_mass * link.gravity * link.length  # as beam._link_forces forms it
        positions = np.arange(dofs) if model.link_positions is None else model.link_positions
        arrays = {
            "positions": np.ascontiguousarray(positions, dtype=np.int64),
            "stiffness_matrix": np.ascontiguousarray(model.stiffness_matrix, dtype=np.float64),
            "damping_vector": np.ascontiguousarray(model.damping_vector, dtype=np.float64),
            "gravity_scaled": np.ascontiguousarray(mbgl * model.gravity_vector, dtype=np.float64),
            "mean_vector": np.ascontiguousarray(model.mean_vector, dtype=np.float64),
            "base_column": np.ascontiguousarray(model.base_mass[1:, 0], dtype=np.float64),
            "inertia_rows": np.ascontiguousarray(model.inertia_rows, dtype=np.float64),
            "mean": np.ascontiguousarray(model.mean, dtype=np.float64),
        }
        b.plant, b.n_state, b.dofs, b.backlash = 1, int(model.n_state), dofs, int(model.backlash)
        b.base_row, b.mode_row = int(model.base_index), int(model.mode_index)
        for name in _BEAM_ARRAYS:
            setattr(b, name, arrays[name].ctypes.data)
        b.mbgl, b.ml2 = float(mbgl), float(link.beam_mass * link.length**2)
        b.half_backlash = float(0.5 * motor.backlash)
        b.gear_stiffness, b.gear_damping = float(motor.gear_stiffness), float(motor.gear_damping)
        return tuple(arrays.values())

    @staticmethod
    def _set_channel(b: _Batch, channel: Any) -> None:
        """The rig channel's constants in the batch (its own, :func:`flexarm_env.sensors.channel_filter`'s)."""
        if channel is None:
            b.channel, b.faults, b.ring, b.lag = 0, 0, 1, 0
            return
        b.channel, b.faults, b.ring, b.lag = 1, int(channel.faults.active), int(channel.size), int(channel.lag)
        b.alpha, b.frac = float(channel.alpha), float(channel.frac)
        b.omega, b.drift_scale = float(channel.omega), float(channel.drift_scale)

    @contextlib.contextmanager
    def counting(self) -> Iterator[dict[str, int]]:
        """Run this kernel's calls through the counting build inside the ``with`` block.

        Yields a dict that holds, after the block, the operations counted in it by name (see
        :func:`count_flops`). The counting build computes the same sample as the kernel, without its
        vector math and vectorization (so not bit for bit).
        """
        library = load_counting()
        if library is None:
            raise RuntimeError(f"the kernel's counting build is not available: {counting_reason()}")
        names = library.flexarm_flop_names().decode().split(",")
        values = (ctypes.c_int64 * len(names))()
        library.flexarm_flop_counts(values, 1)  # zero the counters
        counts: dict[str, int] = {}
        saved, self._library = self._library, library
        try:
            yield counts
        finally:
            self._library = saved
            library.flexarm_flop_counts(values, 1)
            counts.update(zip(names, values))

    def __getstate__(self) -> dict[str, Any]:
        # The library and the C struct hold addresses: pickle the arguments and rebuild from them.
        return {"args": self._args}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(*state["args"])  # type: ignore[misc]

    def bind(
        self, arrays: dict[str, np.ndarray], noise: np.ndarray | None, noise_offset: np.ndarray, noise_width: int = 1
    ) -> None:
        """Point the kernel at the env's arrays (kept alive here until the next bind).

        ``arrays`` maps ``x`` (n_state, n), ``mass``, ``integral``, ``motor_torque``, ``theta_read``,
        ``rate``, ``torque_read``, ``bias``, ``gripper``, ``offset``, ``gamma`` (float64, n), ``ref``
        (3, length), ``base``, ``step``, ``cursor``, ``n_steps`` (int64, n: the samples after which
        each arm is truncated, read by :meth:`step`), and for the ideal motor ``stage``
        (3, length) and ``stage_base`` (int64, n). On the beam, ``tip`` (n) and ``inverse`` (f, f, n)
        (:meth:`flexarm_env.plant.BeamPlant.payload_data`); with the rig's channel, the arrays of
        :data:`CHANNEL_FLOATS` and :data:`CHANNEL_INTS` (n) and ``history`` (n, ring). ``noise`` is the
        flat block of standard normals (None without noise); sample ``i`` reads its ``noise_width``
        values from ``noise[noise_offset[i] + cursor[i] * noise_width]`` on.
        """
        b = self._batch
        n = b.n
        shapes: dict[str, tuple[int, ...]] = {
            "x": (self.n_state, n),
            **{name: (n,) for name in (*ARM_FLOATS, "gamma", "base", "step", "cursor", "n_steps")},
        }
        if b.plant == 1:
            free = b.dofs - (1 if b.mode == 2 and not b.backlash else 0)  # a prescribed base: the free block
            shapes.update(tip=(n,), inverse=(free, free, n))
        else:
            arrays = {**arrays, "tip": np.zeros(n), "inverse": np.zeros(1)}
        if b.channel == 1:
            shapes.update({name: (n,) for name in (*CHANNEL_FLOATS, *CHANNEL_INTS)}, history=(n, b.ring))
        else:  # the paper's channel: the observation's torque is the reading itself, always fresh
            unused = {name: np.zeros(n) for name in CHANNEL_FLOATS}
            unused.update({name: np.zeros(n, dtype=np.int64) for name in CHANNEL_INTS}, history=np.zeros((n, 1)))
            arrays = {**unused, **arrays, "held": arrays["torque_read"], "fresh": self._fresh}
        for name, shape in shapes.items():  # check everything before changing anything
            if name not in arrays or arrays[name].shape != shape:
                got = arrays[name].shape if name in arrays else None
                raise ValueError(f"kernel array {name!r} must have shape {shape}, got {got}")
        if b.mode == 2:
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
            noise, noise_offset, advance, noise_width = np.zeros(1), np.zeros(n, dtype=np.int64), 0, 0
            arrays = {**arrays, "cursor": np.zeros(n, dtype=np.int64)}
        else:
            if noise_width < 1 or (b.channel == 0 and noise_width != 1) or noise_width > 2:
                raise ValueError(f"noise_width must be 1 (or 2 on the rig's channel), got {noise_width!r}")
            advance = 1
        floats = ("x", *ARM_FLOATS, "gamma", "ref", "stage", "tip", "inverse", "history", *CHANNEL_FLOATS)
        pointers = {name: _pointer(arrays[name], np.float64, name) for name in floats}
        ints = ("base", "step", "cursor", "stage_base", *CHANNEL_INTS)
        pointers.update({name: _pointer(arrays[name], np.int64, name) for name in ints})
        pointers.update(
            noise=_pointer(noise, np.float64, "noise"), noise_offset=_pointer(noise_offset, np.int64, "noise_offset")
        )
        n_steps = _pointer(arrays["n_steps"], np.int64, "n_steps")
        for name, pointer in pointers.items():
            setattr(b, name, pointer)
        self._n_steps_p = n_steps
        b.ref_len, b.stage_len, b.noise_advance = arrays["ref"].shape[1], arrays["stage"].shape[1], advance
        b.noise_width = noise_width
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

    def advance_run(self, count: int) -> tuple[int, int]:
        """Up to ``count`` samples of all arms (:meth:`advance` with every arm live), stopping after the first
        that leaves an arm flagged. Returns the samples run and the number of flagged arms after the last.

        For the samples of one env step that the env knows to hold no event, fault, noise refill or
        episode end.
        """
        done = self._library.flexarm_advance_run(
            self._ref, self._action_p, self._nonfinite_p, self._strained_p, count, self._run_flagged_p
        )
        return int(done), int(self._run_flagged[0])

    def step(
        self,
        action: np.ndarray,
        live: np.ndarray | None = None,
        reset: np.ndarray | None = None,
        template: np.ndarray | None = None,
        base: int = 0,
        bias_std: float = 0.0,
        samples: int = 1,
    ) -> int:
        """:meth:`start`, ``samples`` :meth:`advance` and the kernel's part of :meth:`finish` in one call.

        After a sample that flags an arm or ends an arm's episode (``n_steps``), only the arms still
        running run on (the env's loop): for an env step with no event, fault, noise refill or leak.

        ``live`` (bool, n) as for :meth:`advance`: the arms held out (reset before, or here) sit the
        sample out, and their reward is 0 (an arm whose state became non-finite gets -1e3, the env's
        penalty). With ``reset`` (bool, n), the arms where it is True first start an episode from
        ``template``, ``base`` and ``bias_std`` as :meth:`reset` starts them, after the paper
        channel's start (their bias cleared), once the actions are checked: the env's autoresets of
        the step on the paper's channel, when they all start alike (the caller holds them out of
        ``live`` and checked that their noise blocks hold two samples). Returns -1, and changes
        nothing, if an action is not finite; else the number of flagged arms. The outputs are then
        read with :meth:`outputs`, the episode ends in :attr:`truncated` (the arms that ran, were not
        flagged and reached their last sample) and :attr:`ends` (how many, and the fewest samples any
        arm has left).
        """
        self.given[:] = action
        if live is not None:
            self._live[:] = live
        reset_p = None
        if reset is not None:
            assert template is not None and self._batch.channel == 0, "autoresets in the step are the paper channel's"
            self._resetting[:] = reset
            if template is not self._start_of:  # one template for many steps: copied once
                self._start[: template.size] = template
                self._start_of = template
            reset_p = self._resetting_p
        return self._library.flexarm_step(
            self._ref,
            self._given_p,
            self._action_p,
            None if live is None else self._live_p,
            self._nonfinite_p,
            self._strained_p,
            self._obs_p,
            self._reward_p,
            reset_p,
            self._start_p,
            int(base),
            float(bias_std),
            self._n_steps_p,
            self._truncated_p,
            self._ends_p,
            int(samples),
            self._running_p,
        )

    def outputs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The observations (n, 7), rewards and info values of the last :meth:`finish` or :meth:`step`, new arrays."""
        return self.obs.copy(), self.reward.copy(), self.info.copy()

    def finish(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The float32 observations (n, 7), rewards (n,) and info values (:data:`INFO_ROWS`, n), new arrays."""
        self._library.flexarm_finish(self._ref, self._action_p, self._nonfinite_p, self._obs_p, self._reward_p)
        return self.outputs()

    def reset(self, index: np.ndarray, template: np.ndarray, base: int, bias_std: float) -> None:
        """Start an episode of the arms ``index`` (int64) from one ``template``, in the bound arrays.

        ``template`` (float64) holds one arm's rest state (``n_state`` values), integral, motor
        torque, encoder reading, true gauge torque and payload, then on the beam its tip mass and
        inverse mass matrix; ``base`` is the offset of its reference table. Each arm takes two
        samples of its noise stream: the tare bias (``bias_std`` times the first's first value) and
        the first reading's noise; on the rig's channel the filter and the delay line are primed at
        rest. The env runs the channel's episode draws before (``TorqueChannel.start``).
        """
        m, size = len(index), len(template)
        if m > self._reset_index.size or size > self._template.size:
            raise ValueError(f"reset of {m} arms from a template of {size} values; at most {self._reset_index.size}")
        self._reset_index[:m] = index  # into buffers whose addresses are known: no ctypes lookup per call
        self._template[:size] = template
        self._library.flexarm_reset(self._ref, self._reset_index_p, m, self._template_p, int(base), float(bias_std))

    def tanh(self, z: np.ndarray) -> np.ndarray:
        """The kernel's ``tanh`` (``fl_tanh``, :func:`flexarm_env.elementary.tanh`) of float64 values, for tests."""
        z = np.ascontiguousarray(z, dtype=np.float64)
        out = np.empty_like(z)
        self._library.flexarm_tanh(z.size, z.ctypes.data, out.ctypes.data)
        return out


def elementary(name: str, x: np.ndarray) -> np.ndarray:
    """The kernel's function ``name`` (one of :data:`ELEMENTARY`, from ``_elementary.h``) of a float64 array.

    For the tests: the values come from a loop vectorized as the kernel's are, and
    :mod:`flexarm_env.elementary` is the same function in numpy. Needs the built kernel.
    """
    library = load()
    if library is None:
        raise RuntimeError(unavailable_reason())
    x = np.ascontiguousarray(x, dtype=np.float64)
    out = np.empty_like(x)
    library.flexarm_elementary(ELEMENTARY.index(name), x.size, x.ctypes.data, out.ctypes.data)
    return out
