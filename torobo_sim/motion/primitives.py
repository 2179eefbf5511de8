"""Movement primitives A-D and the PFSM over them.

One module shared by the scripted human (what it imposes) and by the datasets (what the
PV-RNN learns). Everything is in normalised joint units (see ``torobo_sim.robot.joints``),
in the order of ``OBSERVED_JOINTS``: (left shoulder, left elbow, right shoulder, right elbow).

Every primitive is a cyclic 4-D trajectory of period ``PERIOD`` = 20 network steps that
starts and ends at the neutral posture x = 0, so PFSM transitions at a cycle's end are
continuous in position.
"""

from __future__ import annotations

import numpy as np

from torobo_sim.errors import UserError

PERIOD = 20  # network steps per primitive cycle (2 s at 10 Hz)
NAMES = ("A", "B", "C", "D")


def primitive_at(name: str, phase: np.ndarray | float, amplitude: float = 1.0) -> np.ndarray:
    """Value of primitive ``name`` at ``phase`` (in cycles; 1.0 = one full period).

    Returns an array of shape ``phase.shape + (4,)`` in normalised units:

    - A "swing together": both arms flex shoulder and elbow in phase.
    - B "alternate": the right arm mirrors A in anti-phase.
    - C "reach": elbows counter-rotate against the shoulders, both arms together.
    - D "double beat": shoulders beat twice per cycle under one slow elbow wave.
    """
    p = 2.0 * np.pi * np.asarray(phase, dtype=float)
    s1, s2 = np.sin(p), np.sin(2.0 * p)
    if name == "A":
        x = (0.7 * s1, 0.5 * s1, 0.7 * s1, 0.5 * s1)
    elif name == "B":
        x = (0.7 * s1, 0.5 * s1, -0.7 * s1, -0.5 * s1)
    elif name == "C":
        x = (0.7 * s1, -0.5 * s1, 0.7 * s1, -0.5 * s1)
    elif name == "D":
        x = (0.5 * s2, 0.6 * s1, 0.5 * s2, 0.6 * s1)
    else:
        raise UserError(f"unknown primitive {name!r}: expected one of {', '.join(NAMES)}")
    return amplitude * np.stack(x, axis=-1)


def primitive_cycle(name: str) -> np.ndarray:
    """One cycle of primitive ``name`` sampled at the network rate: shape (PERIOD, 4)."""
    return primitive_at(name, np.arange(PERIOD) / PERIOD)


def check_primitive(name: str) -> str:
    """Return ``name`` if it is a primitive, else raise a one-line UserError."""
    if name not in NAMES:
        raise UserError(f"unknown primitive {name!r}: expected one of {', '.join(NAMES)}")
    return name


# PFSM: at the end of each cycle, the next primitive is drawn from TRANSITIONS[current].
# Transitions not listed have probability zero and never happen (FORBIDDEN).
TRANSITIONS: dict[str, dict[str, float]] = {
    "A": {"A": 0.6, "B": 0.4},
    "B": {"B": 0.5, "C": 0.5},
    "C": {"C": 0.6, "D": 0.4},
    "D": {"D": 0.5, "A": 0.5},
}
FORBIDDEN: tuple[tuple[str, str], ...] = tuple(
    (a, b) for a in NAMES for b in NAMES if b not in TRANSITIONS[a]
)


def transition_matrix() -> np.ndarray:
    """The PFSM as a row-stochastic 4x4 matrix P[i, j] = P(next = NAMES[j] | now = NAMES[i])."""
    P = np.zeros((len(NAMES), len(NAMES)))
    for i, a in enumerate(NAMES):
        for b, p in TRANSITIONS[a].items():
            P[i, NAMES.index(b)] = p
    return P


def sample_pfsm(n_cycles: int, rng: np.random.Generator, start: str | None = None) -> list[str]:
    """A sequence of ``n_cycles`` primitive names drawn from the PFSM.

    The first primitive is ``start`` or uniform over NAMES.
    """
    P = transition_matrix()
    i = NAMES.index(check_primitive(start)) if start else int(rng.integers(len(NAMES)))
    out = []
    for _ in range(n_cycles):
        out.append(NAMES[i])
        i = int(rng.choice(len(NAMES), p=P[i]))
    return out


def render_cycles(names: list[str]) -> np.ndarray:
    """Concatenate one cycle per name: shape (len(names) * PERIOD, 4)."""
    return np.concatenate([primitive_cycle(n) for n in names], axis=0)


def generate_pfsm_dataset(n_sequences: int = 10, n_cycles: int = 200, seed: int = 0):
    """The Tasks 1/2 training set: ``n_sequences`` PFSM sequences of ``n_cycles`` cycles.

    Returns ``(x, labels)``: x of shape (n_sequences, n_cycles * PERIOD, 4), float32,
    normalised units; labels of shape (n_sequences, n_cycles), the primitive of each cycle.
    Deterministic under ``seed``.
    """
    rng = np.random.default_rng(seed)
    labels = [sample_pfsm(n_cycles, rng) for _ in range(n_sequences)]
    x = np.stack([render_cycles(seq) for seq in labels]).astype(np.float32)
    return x, np.array(labels)


def count_transitions(labels) -> np.ndarray:
    """Counts C[i, j] of consecutive cycles NAMES[i] -> NAMES[j] over one or more sequences."""
    C = np.zeros((len(NAMES), len(NAMES)), dtype=int)
    seqs = [labels] if np.ndim(labels) == 1 else labels
    for seq in seqs:
        for a, b in zip(seq[:-1], seq[1:]):
            C[NAMES.index(a), NAMES.index(b)] += 1
    return C


def classify_cycle(cycle: np.ndarray) -> str:
    """The primitive nearest (Euclidean, over the whole cycle) to one (PERIOD, 4) cycle."""
    d = [np.linalg.norm(cycle - primitive_cycle(n)) for n in NAMES]
    return NAMES[int(np.argmin(d))]
