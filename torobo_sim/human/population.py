"""A population of human operators: one operator seed draws one person from a task's
``[human.population]`` (``params.PopulationParams``; the ranges and their sources:
docs/operators.md).

``draw_operator(task, seed)`` uses one numpy Generator, ``operator_generator(seed)``, and draws
in a fixed order, every draw made whether or not its key is in the table (so adding a key to the
population leaves the other keys' values as they were):

1. one uniform u_k per key k of ``POPULATION_FIELDS``, in its order; a key the table gives
   takes ``population_value`` = low + u_k (high - low), a key it leaves out the task's value;
2. one standard normal z_b per boundary b of the schedule (a step where (phase, primitive)
   changes): ``boundary_shift`` moves the boundary by round(z_b sigma_j / dt) network steps,
   sigma_j the operator's timing jitter, bounded so that every segment keeps at least one step;
3. per hand a tremor phase phi_h ~ U[0, 2 pi) and a unit direction u_h (a normalised
   standard-normal 3-vector): ``tremor_force``.

The operator's ``[human]`` is the task's with the drawn stiffness, damping, reaction delay,
effort gain (``integral_gain``) and force limit; its schedule is the task's with the shifted
boundaries; with a tremor amplitude above 0 its hands are ``TremorHuman``. A task without a
population is left exactly as it is (``apply_operator`` returns it unchanged).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numba import njit

from torobo_sim import kernel_cache
from torobo_sim.params import POPULATION_FIELDS
from torobo_sim.robot import model as rm

# The operator's stream: its own spawn key beside the seed, so that operator seed S and run seed
# S (the regulator's stream, ``Task.seeds``) are different Generators.
OPERATOR_STREAM = 25
# The keys of [human.population] that are [human] fields of the same name.
HUMAN_KEYS = ("stiffness", "damping", "reaction_delay", "integral_gain", "max_force")


def operator_generator(seed: int) -> np.random.Generator:
    """The operator's Generator: ``np.random.default_rng([seed, OPERATOR_STREAM])``."""
    return np.random.default_rng([int(seed), OPERATOR_STREAM])


def population_value(low: float, high: float, u: float) -> float:
    """One operator's value of a population key: v = low + u (high - low), u ~ U[0, 1)."""
    return float(low + u * (high - low))


def boundary_shift(z: float, jitter: float, left: int, right: int, dt: float = rm.NETWORK_DT) -> int:
    """The shift (network steps; > 0: later) of a schedule boundary between a segment of
    ``left`` steps and one of ``right`` steps:

        s = clip(round(z sigma_j / dt), -m, m),   m = floor((min(left, right) - 1) / 2)

    (two shifts that meet in one segment take at most 2 m <= its length - 1 steps from it)."""
    m = (min(int(left), int(right)) - 1) // 2
    return int(np.clip(int(round(z * jitter / dt)), -m, m))


def tremor_force(amplitude: float, frequency: float, phase: float, direction: np.ndarray, t: float) -> np.ndarray:
    """The tremor of one hand at time t: F_tr(t) = A sin(2 pi f t + phi) u (N, world)."""
    return amplitude * math.sin(2.0 * math.pi * frequency * t + phase) * np.asarray(direction, dtype=float)


def segments(phases, primitives) -> list[tuple[int, int]]:
    """(start, length) of each run of equal (phase, primitive) in a schedule."""
    out, start, n = [], 0, len(phases)
    for t in range(1, n + 1):
        if t == n or (phases[t], primitives[t]) != (phases[start], primitives[start]):
            out.append((start, t - start))
            start = t
    return out


def shifted_schedule(phases, primitives, shifts) -> tuple[tuple, tuple]:
    """The schedule with boundary b (the start of segment b + 1) moved by ``shifts[b]`` steps:
    the segment before it ends, and the one after it starts, that much later."""
    segs = segments(phases, primitives)
    starts = [s for s, _ in segs] + [len(phases)]
    for b, s in enumerate(shifts):
        starts[b + 1] += int(s)
    out_ph, out_pr = [], []
    for i, (s, _length) in enumerate(segs):
        n = starts[i + 1] - starts[i]
        out_ph += [phases[s]] * n
        out_pr += [primitives[s]] * n
    return tuple(out_ph), tuple(out_pr)


@dataclasses.dataclass(frozen=True)
class Operator:
    """One drawn operator: its seed, every population key's value (``values``), its ``[human]``
    (``human``), its schedule's boundary shifts (steps) and its hands' tremor phases and
    directions."""

    seed: int
    values: dict
    human: object          # params.HumanParams
    shifts: tuple
    tremor_phase: tuple    # (2,) rad
    tremor_direction: tuple  # (2, 3) unit vectors

    @property
    def trembles(self) -> bool:
        return self.values["tremor_amplitude"] > 0

    def record(self, population) -> dict:
        """What a log's metadata records of the operator (``logs.metadata``'s ``operator``)."""
        return {"seed": self.seed, "population": population.as_dict(), "values": dict(self.values),
                "boundary_shifts": list(self.shifts), "tremor_phase": list(self.tremor_phase),
                "tremor_direction": [list(d) for d in self.tremor_direction]}


def draw_operator(task, seed: int) -> Operator:
    """The operator of seed ``seed`` from ``task``'s ``[human.population]`` (module docstring)."""
    population = task.human.population
    ranges = dict(population.ranges)
    rng = operator_generator(seed)
    u = rng.random(len(POPULATION_FIELDS))
    base = task.human.as_dict()
    defaults = {"jitter": 0.0, "tremor_amplitude": 0.0, "tremor_frequency": 10.0}
    values = {}
    for k, key in enumerate(POPULATION_FIELDS):
        if key in ranges:
            values[key] = population_value(*ranges[key], u[k])
        else:
            values[key] = float(base[key]) if key in HUMAN_KEYS else defaults[key]
    segs = segments(task.phases, task.primitives)
    z = rng.standard_normal(max(len(segs) - 1, 0))
    shifts = tuple(boundary_shift(z[b], values["jitter"], segs[b][1], segs[b + 1][1]) for b in range(len(z)))
    phase = rng.uniform(0.0, 2.0 * math.pi, 2)
    d = rng.standard_normal((2, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    human = task.human.replace(**{k: values[k] for k in HUMAN_KEYS})
    return Operator(seed=int(seed), values=values, human=human, shifts=shifts,
                    tremor_phase=tuple(float(p) for p in phase),
                    tremor_direction=tuple(tuple(float(x) for x in row) for row in d))


def apply_operator(task, seed: int):
    """``(task, operator)``: the task as one operator of its population performs it, the
    operator seed being ``[human] operator`` if set, else the run seed ``seed``; a task without
    a ``[human.population]`` comes back unchanged, with operator None."""
    if task.human.population is None:
        return task, None
    op = draw_operator(task, seed if task.human.operator is None else task.human.operator)
    phases, primitives = shifted_schedule(task.phases, task.primitives, op.shifts)
    return dataclasses.replace(task, human=op.human, phases=phases, primitives=primitives), op


@njit(cache=True)
def _tremor_kernel(t, active, tremor, site_xpos, xipos, site_ids, body_ids, max_force, xfrc, force, force_sum):
    """Adds each hand's tremor (``tremor_force``; ``tremor`` (2, 6) = A, f, phi, u) to the
    force the scripted hand applies this physics step, the sum capped at F_max again, with
    its torque about the body's COM; updates ``xfrc``, ``force`` and ``force_sum``."""
    if not active:
        return
    for h in range(2):
        s = site_ids[h]
        b = body_ids[h]
        a = tremor[h, 0] * math.sin(2.0 * math.pi * tremor[h, 1] * t + tremor[h, 2])
        f0 = force[h, 0] + a * tremor[h, 3]
        f1 = force[h, 1] + a * tremor[h, 4]
        f2 = force[h, 2] + a * tremor[h, 5]
        n = math.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
        if n > max_force:
            c = max_force / n
            f0, f1, f2 = f0 * c, f1 * c, f2 * c
        d0, d1, d2 = f0 - force[h, 0], f1 - force[h, 1], f2 - force[h, 2]
        r0 = site_xpos[s, 0] - xipos[b, 0]
        r1 = site_xpos[s, 1] - xipos[b, 1]
        r2 = site_xpos[s, 2] - xipos[b, 2]
        xfrc[b, 0] += d0
        xfrc[b, 1] += d1
        xfrc[b, 2] += d2
        xfrc[b, 3] += r1 * d2 - r2 * d1
        xfrc[b, 4] += r2 * d0 - r0 * d2
        xfrc[b, 5] += r0 * d1 - r1 * d0
        force[h, 0], force[h, 1], force[h, 2] = f0, f1, f2
        force_sum[h, 0] += d0
        force_sum[h, 1] += d1
        force_sum[h, 2] += d2


class TremorHuman:
    """The scripted hands of an operator who trembles: each physics step the scripted force
    (``human.scripted``) plus ``tremor_force``, capped at the operator's F_max. Everything else
    is the scripted human's."""

    def __init__(self, scripted, operator: Operator):
        self.scripted = scripted
        v = operator.values
        self.tremor = np.array([[v["tremor_amplitude"], v["tremor_frequency"], operator.tremor_phase[h],
                                 *operator.tremor_direction[h]] for h in range(2)])
        self._data = scripted.data

    def __getattr__(self, name):
        return getattr(self.scripted, name)

    def physics_step(self, k: int) -> None:
        s = self.scripted
        s.physics_step(k)
        _tremor_kernel(float(self._data.time), s.active, self.tremor, s._site_xpos, s._xipos, s.site_ids,
                       s.body_ids, s.max_force, s._xfrc, s.force, s.force_sum)


def operator_human(operator: Operator, injected=None):
    """The ``human`` factory (``env.sim.ToroboTask``) of an operator: its scripted hands
    trembling (``TremorHuman``), under an injected human ``injected`` if there is one; None
    where the operator does not tremble and nothing is injected."""
    if not operator.trembles:
        return injected

    def make(model, data, scripted):
        hands = TremorHuman(scripted, operator)
        return hands if injected is None else injected(model, data, hands)

    return make


kernel_cache.guard(globals())  # numba caches on this file alone: recompile when a source it imports changed
