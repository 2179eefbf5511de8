"""Figures for the docs (docs/robot.md): ``python -m torobo_sim.robot.figures`` writes
docs/primitives.png (primitives A-D) and docs/kinesthetic_seed101.png (a Task 3 recording
against the human's intention)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from torobo_sim.fileio import atomic_write
from torobo_sim.motion.primitives import NAMES, PERIOD, primitive_at
from torobo_sim.paths import MODELS_DIR, ROOT
from torobo_sim.robot.joints import OBSERVED_JOINTS


def plot_primitives(out: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 4, figsize=(14, 3.6), sharey=True)
    ph = np.linspace(0, 1, 201)
    for ax, n in zip(axes, NAMES):
        x = primitive_at(n, ph)
        for i, j in enumerate(OBSERVED_JOINTS):
            left = j.startswith("left")
            ax.plot(ph * PERIOD, x[:, i], color=f"C{i % 2}", ls="-" if left else (0, (4, 3)),
                    lw=2.5 if left else 1.5, label=j)
        ax.set_title(f"primitive {n}")
        ax.set_xlabel("network step in the cycle (10 Hz)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("normalised angle")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=8)
    fig.suptitle("Primitives A-D (one 2 s cycle = 20 network steps; dashed = right arm, identical to the left in A, C and D)", fontsize=10)
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    with atomic_write(out) as f:
        fig.savefig(f, dpi=100, format="png")
    plt.close(fig)


def plot_kinesthetic(npz: Path, out: Path, steps: int = 400) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    z = np.load(npz)
    meta = json.loads(str(z["meta"]))
    fig, axes = plt.subplots(4, 1, figsize=(12, 7), sharex=True)
    for i in range(4):
        axes[i].plot(z["x_intended"][:steps, i], color="0.6", label="human's intention")
        axes[i].plot(z["x"][:steps, i], label="recorded x (robot)")
        axes[i].set_ylabel(OBSERVED_JOINTS[i], fontsize=8)
    lab = z["labels"][:steps]
    for t in range(1, len(lab)):
        if lab[t] != lab[t - 1]:
            for a in axes:
                a.axvline(t, color="k", lw=0.4, alpha=0.4)
    axes[0].legend(fontsize=8, loc="upper right")
    axes[-1].set_xlabel("network step")
    axes[0].set_title(f"kinesthetic recording, seed {meta['seed']} (first {steps} of {meta['steps']} steps; "
                      "vertical lines: the human changes primitive)", fontsize=10)
    fig.tight_layout()
    with atomic_write(out) as f:
        fig.savefig(f, dpi=80, format="png")
    plt.close(fig)


if __name__ == "__main__":
    plot_primitives(ROOT / "docs" / "primitives.png")
    plot_kinesthetic(MODELS_DIR / "data" / "kinesthetic_seed101.npz", ROOT / "docs" / "kinesthetic_seed101.png")
