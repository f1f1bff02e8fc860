"""The sensors' random samples: one stream per arm, drawn ahead in blocks from the arm's own generator.

Every env (single or vector) reads, for each arm and each sensor sample, ``width`` normal draws
from the arm's generator: the strain-gauge's white noise (standard deviation ``scales[0]``) and,
on the rig tier, the tare drift's increment (``scales[1]``). Drawing one sample at a time costs a
generator call per sample; :class:`NoiseStreams` draws up to :data:`NOISE_BLOCK` samples per call
instead, which numpy's generators turn into the very same numbers (``normal(size=k)`` continues
the stream exactly as ``k`` single draws would). Whoever else draws from the generator first
calls :meth:`NoiseStreams.rewind`, which puts the generator back just after the samples used, so
the stream an env's user sees is that of one draw per sample.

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


class NoiseStreams:
    """Per-arm blocks of sensor noise drawn ahead from each arm's generator.

    Parameters
    ----------
    n_arms : int
        Number of arms.
    scales : tuple of float
        Standard deviation of each of the ``width`` draws of a sample (units of the quantity:
        N·m for the white noise, N·m for a drift increment already scaled by ``sqrt(dt)``).
        An empty tuple draws nothing.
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
        self.length = np.zeros(n_arms, dtype=np.int64)  # samples in the current block
        self.offset = np.arange(n_arms, dtype=np.int64) * self.block * self.width
        self._state: list[dict[str, Any] | None] = [None] * n_arms  # generator state before the block
        self._left = np.zeros(n_arms, dtype=np.int64)  # samples of the episode not yet drawn
        #: Reads before some arm's block may run out (a lower bound; 0: check).
        self.refill_in = 0
        self._list: list[float] = []  # arm 0's block as Python floats, for take_one
        self._pos = 0  # take_one's cursor in it (cursor[0] is brought up to date by _sync)

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self.flat = self.values.reshape(-1)  # pickling copies views: make it a view again

    @property
    def active(self) -> bool:
        """True if the streams draw anything."""
        return self.width > 0

    def _sync(self) -> None:
        if self._list:
            self.cursor[0] = self._pos

    def snapshot(self, i: int) -> tuple[Any, ...]:
        """Arm ``i``'s bookkeeping, for :meth:`restore` after a :meth:`rewind` (which leaves the values be)."""
        self._sync()
        return int(self.cursor[i]), int(self.length[i]), self._state[i], int(self._left[i]), self._list

    def restore(self, i: int, snap: tuple[Any, ...]) -> None:
        """Put arm ``i`` back as :meth:`snapshot` found it."""
        self.cursor[i], self.length[i], self._state[i], self._left[i], lst = snap
        if i == 0:
            self._list, self._pos = lst, snap[0]
        self.refill_in = 0

    def start(self, i: int, samples: int) -> None:
        """Arm ``i`` begins an episode of ``samples`` sensor samples; nothing is drawn yet."""
        if i == 0:
            self._list = []
        self._state[i] = None
        self.cursor[i] = self.length[i] = 0
        self._left[i] = samples
        self.refill_in = 0

    def rewind(self, i: int, rng: np.random.Generator) -> None:
        """Put arm ``i``'s generator just after the samples read so far; the block is dropped."""
        self._sync()
        state = self._state[i]
        used, length = int(self.cursor[i]), int(self.length[i])
        self._state[i] = None
        self.cursor[i] = self.length[i] = 0
        self.refill_in = 0
        if i == 0:
            self._list = []
        if state is None or used == length:
            return
        self._left[i] += length - used
        rng.bit_generator.state = state
        if used:
            self._draw(rng, used)

    def _draw(self, rng: np.random.Generator, samples: int) -> NDArray[np.float64]:
        if self.width == 1:
            return rng.normal(0.0, self.scales[0], size=samples)
        return (rng.standard_normal(size=(samples, self.width)) * np.array(self.scales)).reshape(-1)

    def refill(self, i: int, rng: np.random.Generator) -> None:
        """Draw arm ``i``'s next block (at most to the end of its episode, at least one sample)."""
        length = int(max(1, min(self.block, self._left[i])))
        self._state[i] = rng.bit_generator.state
        self.values[i, : length * self.width] = self._draw(rng, length)
        self._left[i] -= length
        self.length[i] = length
        self.cursor[i] = 0
        self.refill_in = 0

    def ready(self, rngs: list[Any]) -> None:
        """Refill the blocks that are used up, before one more sample is read from each arm."""
        if self.refill_in <= 0:
            for i in np.flatnonzero(self.cursor >= self.length).tolist():
                self.refill(i, rngs[i])
            self.refill_in = int(np.min(self.length - self.cursor))
        self.refill_in -= 1

    def take(self, rngs: list[Any], live: NDArray[Any] | None = None) -> NDArray[np.float64]:
        """The next sample of each arm (``live``: a boolean mask or indices; None: all), shape (width, k).

        Arms outside a boolean ``live`` mask do not advance (their row holds a value to ignore).
        """
        self.ready(rngs)
        if live is None or live.dtype == np.bool_:
            index = self.offset + self.cursor * self.width
            self.cursor += 1 if live is None else live
        else:
            index = self.offset[live] + self.cursor[live] * self.width
            self.cursor[live] += 1
        return self.flat[index[None, :] + np.arange(self.width)[:, None]]

    def take_one(self, rng: np.random.Generator) -> float:
        """The next value of arm 0 with ``width == 1``, as a float: the single env's fast read."""
        j = self._pos
        if j >= len(self._list):
            self._sync()
            self.refill(0, rng)
            self._list = self.values[0, : self.length[0]].tolist()
            j = 0
        self._pos = j + 1
        return self._list[j]
