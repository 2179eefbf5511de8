"""A tqdm bar for ``run_episode``'s ``progress(done, total)`` callback, created on the first
completed step so that a run refused for bad input prints no empty bar (used by the
experiment runner and by the commands)."""

from __future__ import annotations

import contextlib


@contextlib.contextmanager
def step_progress(desc: str, **tqdm_kwargs):
    """Yield a ``progress(done, total)`` callable that drives one lazily created bar."""
    from tqdm import tqdm

    bars = []

    def progress(done: int, total: int) -> None:
        if not bars:
            bars.append(tqdm(total=total, desc=desc, unit="step", **tqdm_kwargs))
        bars[0].update(done - bars[0].n)

    try:
        yield progress
    finally:
        for bar in bars:
            bar.close()
