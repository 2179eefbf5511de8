"""The drivers of ``torobo-sim run``: one episode into one log (``run_episode``), and B
episodes of one task and length side by side on one CPU (``run_lockstep``: one batched ER
call per step, each episode writing the log it would write alone).

Both run the one step of ``runner.episode.Episode``; they choose only when to stop (at the
end of the schedule, on SIGINT/SIGTERM, or when the caller's ``stop`` says so). An
interrupted run's log is finished with every completed row and the schema's one
interrupted record.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

from torobo_sim.errors import UserError
from torobo_sim.runner.episode import Episode, build_episode


@dataclass
class EpisodeResult:
    path: Path
    steps: int
    interrupted: bool
    wall_s: float
    switches: int
    summary: dict = field(default_factory=dict)
    steps_s: float = float("nan")  # of wall_s, the network steps alone (run_steps)


def run_steps(ep: Episode, stop) -> None:
    """Step ``ep`` with its regulator until its end or until ``stop.stopped``."""
    while not ep.finished and not stop.stopped:
        ep.step()


def run_episode(task, model_path, policy: str = "adaptive", seed: int = 0, steps: int | None = None,
                out_path=None, force: bool = False, overrides: dict | None = None,
                progress=None, log_transforms: bool = True, live=None, stop=None) -> EpisodeResult:
    """Run one model through one task and log it to ``out_path`` (MCAP).

    Everything that can be checked is checked before the log is created; a simulator
    failure discards the partial log; SIGINT/SIGTERM end the run after the current step
    with a finished, valid log. ``progress`` is an optional callable(step, total).
    ``live``: optional live sinks (``torobo_sim.live``), given each row as it completes.
    ``stop``: optional object whose ``.stopped`` (with ``.signal_name``) ends the run as a
    signal would (a sweep's stop, set by its driver).
    """
    from torobo_sim.runner.interrupt import StopFlag

    if out_path is None:
        raise UserError("run_episode: out_path (the MCAP log to write) is required")
    ep = build_episode(task, model_path, policy=policy, seed=seed, steps=steps, out_path=out_path,
                       force=force, overrides=overrides)
    ep.progress = progress
    t0 = time.perf_counter()
    ep.open_log(live or (), log_transforms=log_transforms)
    try:
        ep.reset()
        with StopFlag() as flag:
            either = _EitherStop(flag, stop)
            t_steps = time.perf_counter()
            run_steps(ep, either)
            steps_s = time.perf_counter() - t_steps
            interrupted = either.stopped and not ep.finished
            if interrupted:
                ep.mark_interrupted("signal" if either.signal_name else "stopped", either.signal_name or "")
    except BaseException:
        ep.discard_log()
        raise
    ep.close_log()
    return EpisodeResult(path=ep.out_path, steps=ep.done, interrupted=interrupted,
                         wall_s=time.perf_counter() - t0, switches=ep.switches, steps_s=steps_s)


def run_lockstep(task, model_paths: list, seeds: list, out_paths: list, policy="adaptive", steps: int | None = None,
                 force: bool = False, overrides: dict | None = None, log_transforms: bool = True) -> list:
    """Run B episodes of one task and length in lockstep on one CPU: B simulations, one batched
    ER call per network step (``BatchedErrorRegression``). Episode b (``model_paths[b]``,
    ``seeds[b]``, ``policy`` or ``policy[b]``) writes ``out_paths[b]``, the same log
    ``run_episode`` writes for it alone. Every input is checked and every episode built before
    any log is created; a failure discards all the partial logs; SIGINT/SIGTERM end all after
    the current step."""
    from torobo_sim.pvrnn.inference import BatchedErrorRegression
    from torobo_sim.runner.interrupt import StopFlag

    n = len(model_paths)
    policies = [policy] * n if isinstance(policy, str) else list(policy)
    if n == 0 or len(seeds) != n or len(out_paths) != n or len(policies) != n:
        raise UserError(f"lockstep: {n} models, {len(seeds)} seeds, {len(out_paths)} outputs, "
                        f"{len(policies)} policies: expected one of each per episode")
    if len({Path(p).resolve() for p in out_paths}) != n:
        raise UserError("lockstep: two episodes write the same output file")
    eps = [build_episode(task, m, policy=p, seed=s, steps=steps, out_path=o, force=force, overrides=overrides)
           for m, s, o, p in zip(model_paths, seeds, out_paths, policies)]
    t0 = time.perf_counter()
    opened = []
    try:
        for ep in eps:
            ep.open_log(log_transforms=log_transforms)
            opened.append(ep)
        ber = BatchedErrorRegression([ep.er for ep in eps])
        xs = [ep.reset() for ep in eps]
        with StopFlag() as stop:
            while not eps[0].finished and not stop.stopped:
                results = ber.step(xs, [ep.w for ep in eps])
                for ep, res in zip(eps, results):
                    ep.step(res=res)
                xs = [ep.x_t for ep in eps]
            interrupted = stop.stopped and not eps[0].finished
            if interrupted:
                for ep in eps:
                    ep.mark_interrupted("signal" if stop.signal_name else "stopped", stop.signal_name or "")
    except BaseException:
        for ep in opened:
            ep.discard_log()
        raise
    for ep in eps:
        ep.close_log()
    wall = time.perf_counter() - t0
    return [EpisodeResult(path=ep.out_path, steps=ep.done, interrupted=interrupted, wall_s=wall, switches=ep.switches)
            for ep in eps]


class _EitherStop:
    """Stopped when the run's own signal flag or the caller's ``stop`` is."""

    def __init__(self, flag, other=None):
        self._flags = [f for f in (flag, other) if f is not None]

    @property
    def stopped(self) -> bool:
        return any(f.stopped for f in self._flags)

    @property
    def signal_name(self):
        return next((f.signal_name for f in self._flags if f.stopped), None)
