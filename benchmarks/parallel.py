"""Ordered parallel map with a progress bar, shared by the benchmark commands."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TypeVar

T = TypeVar("T")
R = TypeVar("R")


def run_ordered(
    fn: Callable[[T], R], items: Sequence[T], jobs: int, progress: bool, desc: str, unit: str = "run"
) -> list[R]:
    """``[fn(item) for item in items]`` in ``jobs`` processes, in order, with a tqdm bar.

    ``fn`` must be a module-level function (it is pickled to the workers); the results do not
    depend on ``jobs``.
    """
    from tqdm import tqdm

    results: list[R] = []
    with tqdm(total=len(items), desc=desc, disable=not progress, unit=unit) as bar:
        if jobs == 1:
            for item in items:
                results.append(fn(item))
                bar.update()
        else:
            from concurrent.futures import ProcessPoolExecutor

            with ProcessPoolExecutor(max_workers=jobs) as pool:
                for result in pool.map(fn, items, chunksize=1):
                    results.append(result)
                    bar.update()
    return results
