"""The sensors' random samples: one stream per arm, from a generator of its own, drawn ahead in blocks.

An arm draws from two generators, both made from its seed (the same in a single env and in a
vector env, so their trajectories are equal):

- ``np_random``, the env's episode generator: the scenario's draws (pick_and_place's masses …) and
  the sensors' per-episode draws (tare bias, mains amplitude and phase, fault schedule), at reset;
- the *sensor stream* (:func:`sensor_generator`, spawned from ``np_random`` when it is seeded):
  ``width`` standard normal draws per sensor sample — the strain gauge's white noise (times
  ``scales[0]``) and, on the rig tier, the tare drift's increment (times ``scales[1]``) — and, at
  each reset, one sample whose first value makes the episode's tare bias; continued across
  episodes.

Drawing one sample at a time would cost a generator call per sample; :class:`NoiseStreams` draws
up to :data:`NOISE_BLOCK` samples per call instead, which numpy's generators turn into the very
same numbers (``normal(size=k)`` continues the stream exactly as ``k`` single draws would). The
sensor stream is drawn by nothing else, so nothing is ever drawn twice or put back, and a reset
costs no draw at all.

Layout: arm ``i``'s block is row ``i`` of :attr:`NoiseStreams.values`, sample ``j`` at columns
``j·width … j·width + width − 1``; the compiled kernel reads ``flat[offset[i] + cursor[i]]`` with
``width = 1``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

#: Longest block of samples drawn at once per arm.
NOISE_BLOCK = 4096


def sensor_generator(episode: np.random.Generator) -> np.random.Generator:
    """The sensor stream's generator of an arm whose episode generator ``episode`` was just seeded.

    ``episode.spawn(1)[0]``: independent of ``episode``'s own stream, and the same for the same seed.
    """
    return episode.spawn(1)[0]


class NoiseStreams:
    """Per-arm blocks of sensor noise drawn ahead from each arm's sensor generator.

    Parameters
    ----------
    n_arms : int
        Number of arms.
    scales : tuple of float
        Standard deviation of each of the ``width`` draws of a sample, by which the reader
        multiplies the standard normal it reads (N·m for the white noise, N·m for a drift increment
        already scaled by ``sqrt(dt)``). Its length is the width; an empty tuple draws nothing.
    block : int, optional
        Samples per block (default :data:`NOISE_BLOCK`).
    """

    def __init__(self, n_arms: int, scales: tuple[float, ...], block: int | None = None) -> None:
        self.width = len(scales)
        self.scales = tuple(float(s) for s in scales)
        self.block = int(block or NOISE_BLOCK)
        self.values: NDArray[np.float64] = np.zeros((n_arms, self.block * self.width))
        self.flat = self.values.reshape(-1)
        self.cursor = np.zeros(n_arms, dtype=np.int64)  # next sample to read in the block, per arm
        self.length = np.zeros(n_arms, dtype=np.int64)  # samples in the current block (0: none yet)
        self.offset = np.arange(n_arms, dtype=np.int64) * self.block * self.width
        #: Reads before some arm's block may run out (a lower bound; 0: check).
        self.refill_in = 0

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self.flat = self.values.reshape(-1)  # pickling copies views: make it a view again

    @property
    def active(self) -> bool:
        """True if the streams draw anything."""
        return self.width > 0

    def restart(self, i: int) -> None:
        """Arm ``i``'s sensor generator was replaced (a new seed): its block drawn ahead is dropped."""
        self.cursor[i] = self.length[i] = 0
        self.refill_in = 0

    def refill(self, i: int, rng: np.random.Generator) -> None:
        """Draw arm ``i``'s next block of standard normals from its sensor generator ``rng``."""
        self.values[i] = rng.standard_normal(size=self.block * self.width)
        self.length[i] = self.block
        self.cursor[i] = 0
        self.refill_in = 0

    def ready(self, rngs: list[Any]) -> None:
        """Refill the blocks that are used up, before one more sample is read from each arm."""
        if self.refill_in <= 0:
            for i in np.flatnonzero(self.cursor >= self.length).tolist():
                self.refill(i, rngs[i])
            self.refill_in = int(np.min(self.length - self.cursor))
        self.refill_in -= 1

    def take(self, rngs: list[Any], live: NDArray[Any] | None = None, count: int = 1) -> NDArray[np.float64]:
        """The next sample (standard normals) of each arm (``live``: a boolean mask or indices; None: all), (width, k).

        Arms outside a boolean ``live`` mask do not advance (their row holds a value to ignore).
        Streams that draw nothing (``width == 0``) never advance: their cursors stay 0, the
        compiled kernel's only valid index into its one-value stand-in block. ``count`` > 1 (with
        ``live`` indices) takes that many samples of each arm: shape (count · width, k), sample
        ``j``'s values in rows ``j·width …``, the same as ``count`` calls stacked.
        """
        if not self.active:
            indexed = live is not None and live.dtype != np.bool_
            return np.zeros((0, live.size if indexed else self.cursor.size))  # type: ignore[union-attr]
        if count > 1:
            assert live is not None and live.dtype != np.bool_, "several samples are taken of indexed arms only"
            cursor = self.cursor[live]
            if int(np.min(self.length[live] - cursor)) < count:  # a block runs out on the way: one at a time
                return np.concatenate([self.take(rngs, live) for _ in range(count)])
            self.ready(rngs)  # refills no block of these arms (they hold count samples); counts one read
            self.refill_in -= count - 1
            self.cursor[live] = cursor + count
            index = self.offset[live] + cursor * self.width
            return self.flat[index[None, :] + np.arange(count * self.width)[:, None]]
        self.ready(rngs)
        if live is None or live.dtype == np.bool_:
            index = self.offset + self.cursor * self.width
            self.cursor += 1 if live is None else live
        else:
            index = self.offset[live] + self.cursor[live] * self.width
            self.cursor[live] += 1
        return self.flat[index[None, :] + np.arange(self.width)[:, None]]
