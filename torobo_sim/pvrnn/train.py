"""Training a PV-RNN (docs/method.md, sections 1 and 5): Adam, lr 0.001, w_tr = 0.01 on both layers,
weights and the training sequences' A optimised jointly, minimising F (model.free_energy).

Schedules (docs/pvrnn.md, "Training"; their costs in docs/benchmarks.md):

- ``paper``: the original study, full BPTT over each whole sequence, 50,000 epochs.
- ``default``: stateful truncated BPTT. Each sequence is split into chunks of ``chunk_len``
  steps, all chunks of all sequences form one batch (one Adam step per epoch, as in the paper).
  Chunk k starts from the detached end state of chunk k-1 computed in the PREVIOUS epoch
  (zeros in the first epoch); only the first chunk of each sequence starts at the true t = 0
  (zero state, unit-Gaussian prior). A stays per sequence and per time step. The approximation:
  gradients do not flow across chunk borders and chunk starts lag one epoch behind.

The resumable training state (weights, A, Adam moments, carried states, RNG, history) is saved
periodically and atomically under ``runs/train/<name>.state.pt``; the shipped checkpoint holds
only the weights (checkpoint.py).
"""

from __future__ import annotations

import hashlib
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from torobo_sim.datasets import DATA_KINDS, KINESTHETIC, PFSM
from torobo_sim.errors import OutputExists, UserError
from torobo_sim.paths import MODELS_DIR, ROOT
from torobo_sim.pvrnn.model import PVRNN, PVRNNConfig, State, free_energy, init_weights, reconstruction_error
from torobo_sim.pvrnn.fast_bptt import fused_recurrence

W_TRAIN = (0.01, 0.01)
LR = 1e-3
SCHEDULES = {
    # name: (chunk_len or None for full BPTT, default epochs)
    "default": (100, 5000),
    "paper": (None, 50_000),
}
TASK3_GLOB = "kinesthetic_seed*.npz"


# ---------------------------------------------------------------- data


def data_hash(x: np.ndarray, mask: np.ndarray) -> str:
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(x, dtype=np.float32).tobytes())
    h.update(np.ascontiguousarray(mask, dtype=np.float32).tobytes())
    return h.hexdigest()[:16]


def load_data(kind: str, data_dir: Path | None = None):
    """-> (x (N, T, 4) float32, mask (N, T) float32, info dict). Task 3 sequences are padded."""
    if kind == PFSM:
        from torobo_sim.motion.primitives import generate_pfsm_dataset

        x, _ = generate_pfsm_dataset(n_sequences=10, n_cycles=200, seed=0)
        mask = np.ones(x.shape[:2], np.float32)
        return x, mask, {"data": PFSM, "data_seed": 0, "lengths": [x.shape[1]] * len(x)}
    if kind == KINESTHETIC:
        data_dir = Path(data_dir or MODELS_DIR / "data")
        files = sorted(data_dir.glob(TASK3_GLOB))
        if not files:
            raise UserError(f"{data_dir}: no Task 3 recordings {TASK3_GLOB} found (run torobo-sim record-kinesthetic)")
        seqs = []
        for f in files:
            try:
                a = np.load(f)["x"].astype(np.float32)
            except Exception as e:  # noqa: BLE001
                raise UserError(f"{f}: cannot read key 'x' ({type(e).__name__})") from None
            if a.ndim != 2 or a.shape[1] != 4 or len(a) < 2 or not np.isfinite(a).all():
                raise UserError(f"{f}: 'x' must be a finite (T, 4) array, got shape {a.shape}")
            seqs.append(a)
        T = max(len(a) for a in seqs)
        x = np.zeros((len(seqs), T, 4), np.float32)
        mask = np.zeros((len(seqs), T), np.float32)
        for i, a in enumerate(seqs):
            x[i, : len(a)], mask[i, : len(a)] = a, 1.0
        return x, mask, {"data": KINESTHETIC, "files": [f.name for f in files], "lengths": [len(a) for a in seqs]}
    raise UserError(f"unknown data {kind!r}: expected one of {', '.join(DATA_KINDS)}")


# ---------------------------------------------------------------- the trainer


@dataclass
class EpochLog:
    loss: float  # F per step (sum over steps / number of real steps)
    recon: float  # mean ||X - X_bar||^2 per step
    kl1: float  # mean raw KL per step, bottom layer
    kl2: float  # mean raw KL per step, top layer


class Trainer:
    def __init__(self, x: np.ndarray, mask: np.ndarray, seed: int, chunk_len: int | None = 100,
                 config: PVRNNConfig | None = None, w=W_TRAIN, lr=LR):
        torch.manual_seed(seed)
        self.seed, self.w = int(seed), tuple(w)
        self.model = init_weights(PVRNN(config), seed)
        N, T, _ = x.shape
        L = T if chunk_len is None else int(chunk_len)
        self.K = -(-T // L)
        Tp = self.K * L
        self.N, self.T, self.L, self.Tp = N, T, L, Tp
        xp = np.zeros((N, Tp, 4), np.float32); xp[:, :T] = x
        mp = np.zeros((N, Tp), np.float32); mp[:, :T] = mask
        self.x = torch.from_numpy(xp).reshape(N * self.K, L, 4)
        self.mask = torch.from_numpy(mp).reshape(N * self.K, L)
        self.n_real = float(mask.sum())
        zs = self.model.config.z_sizes
        self.a_mu = [torch.nn.Parameter(torch.zeros(N, Tp, z)) for z in zs]
        self.a_sigma = [torch.nn.Parameter(torch.zeros(N, Tp, z)) for z in zs]
        self.carry = self.model.zero_state(N * self.K)
        self.t0 = torch.tensor([k == 0 for _ in range(N) for k in range(self.K)])
        self.opt = torch.optim.Adam(list(self.model.parameters()) + self.a_mu + self.a_sigma, lr=lr)
        self.gen = torch.Generator().manual_seed(self.seed + 1_000_003)
        # Full BPTT runs the state recurrence in numba (fast_bptt: thousands of steps of tiny
        # torch calls otherwise); the chunked schedules keep the torch loop, with which the
        # shipped models were trained.
        self.recurrence = fused_recurrence if chunk_len is None else None
        self.epoch = 0
        self.history: list[dict] = []

    def _chunks(self, p):
        return p.reshape(self.N * self.K, self.L, p.shape[-1])

    def train_epoch(self) -> EpochLog:
        B = self.N * self.K
        eps = [torch.randn(B, self.L, z, generator=self.gen) for z in self.model.config.z_sizes]
        out = self.model([self._chunks(a) for a in self.a_mu], [self._chunks(a) for a in self.a_sigma],
                         eps, state0=self.carry, t0=self.t0, recurrence=self.recurrence)
        recon = reconstruction_error(self.x, out["x_bar"])
        F = free_energy(recon, out["kl"], self.w, self.mask)
        self.opt.zero_grad(set_to_none=True)
        F.backward()
        self.opt.step()
        self._advance_carry(out["state"])
        self.epoch += 1
        with torch.no_grad():
            m = self.mask
            log = EpochLog(float(F) / self.n_real, float((recon * m).sum()) / self.n_real,
                           float((out["kl"][..., 0] * m).sum()) / self.n_real,
                           float((out["kl"][..., 1] * m).sum()) / self.n_real)
        self.history.append({"epoch": self.epoch, **log.__dict__})
        return log

    def _advance_carry(self, end: State) -> None:
        """Chunk k's next start = chunk k-1's end state now (detached); first chunks start at zero."""
        def shift(v):
            v = v.detach().reshape(self.N, self.K, -1)
            s = torch.zeros_like(v)
            s[:, 1:] = v[:, :-1]
            return s.reshape(self.N * self.K, -1)
        self.carry = State([shift(v) for v in end.h], [shift(v) for v in end.d])

    # ------------------------------------------------------------ resumable state

    def state_dict(self) -> dict:
        return {"model": self.model.state_dict(), "a_mu": [a.detach() for a in self.a_mu],
                "a_sigma": [a.detach() for a in self.a_sigma], "opt": self.opt.state_dict(),
                "carry_h": self.carry.h, "carry_d": self.carry.d, "gen": self.gen.get_state(),
                "epoch": self.epoch, "history": self.history, "seed": self.seed, "L": self.L}

    def load_state_dict(self, s: dict) -> None:
        if s["seed"] != self.seed or s["L"] != self.L:
            raise UserError(f"training state was made with seed {s['seed']} / chunk {s['L']}, not {self.seed} / {self.L}")
        self.model.load_state_dict(s["model"])
        with torch.no_grad():
            for a, v in zip(self.a_mu + self.a_sigma, s["a_mu"] + s["a_sigma"]):
                a.copy_(v)
        self.opt.load_state_dict(s["opt"])
        self.carry = State(list(s["carry_h"]), list(s["carry_d"]))
        self.gen.set_state(s["gen"])
        self.epoch, self.history = int(s["epoch"]), list(s["history"])


# The fields a training state must have (``Trainer.state_dict`` plus what ``train`` adds).
STATE_FIELDS = ("model", "a_mu", "a_sigma", "opt", "carry_h", "carry_d", "gen", "epoch", "history", "seed", "L",
                "data_hash")


def load_train_state(path: Path) -> dict:
    """A saved training state, read with ``weights_only=True``: tensors, numbers, strings,
    lists and dicts only, never code (a crafted pickle's ``__reduce__`` is refused, not run);
    one-line UserError on anything else."""
    try:
        s = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - a crafted or damaged file is the same user-facing problem
        raise UserError(f"{path}: not a training state of this project ({type(e).__name__}); "
                        "remove it to train anew") from None
    if not isinstance(s, dict) or any(k not in s for k in STATE_FIELDS):
        missing = [k for k in STATE_FIELDS if not isinstance(s, dict) or k not in s]
        raise UserError(f"{path}: not a training state of this project (missing {', '.join(missing[:3])})")
    return s


def train_state_path(out: Path) -> Path:
    return ROOT / "runs" / "train" / f"{Path(out).stem}.state.pt"


def train(data: str, seed: int, out, epochs: int | None = None, schedule: str = "default",
          resume: bool = False, force: bool = False, save_every_s: float = 60.0, quality_seed: int = 0,
          progress: bool = True, data_dir=None, init=None) -> dict:
    """Train, save the shipped checkpoint ``out`` and its card; returns the card."""
    from tqdm import tqdm

    from torobo_sim.pvrnn.checkpoint import atomic_torch_save, atomic_write_json, card_path, save_checkpoint
    from torobo_sim.motion.quality import evaluate_model

    torch.set_num_threads(1)
    out = Path(out)
    if schedule not in SCHEDULES:
        raise UserError(f"unknown schedule {schedule!r}: expected one of {', '.join(SCHEDULES)}")
    if out.suffix != ".pt":
        raise UserError(f"{out}: a checkpoint path must end in .pt")
    from torobo_sim.fileio import check_name_length, check_replaceable

    check_name_length(out)
    if out.exists() and not force:
        raise OutputExists(f"{out}: output file exists")
    if out.exists():
        check_replaceable(out)
    init_model = None
    if init is not None:  # warm start from a shipped checkpoint (checked before any work)
        from torobo_sim.fileio import refuse_same
        from torobo_sim.pvrnn.checkpoint import load_model

        refuse_same(out, init)

        init_model, _ = load_model(init)
    chunk_len, default_epochs = SCHEDULES[schedule]
    if epochs is not None and int(epochs) <= 0:
        raise UserError(f"epochs {epochs}: must be a positive integer")
    epochs = int(epochs or default_epochs)
    x, mask, info = load_data(data, data_dir)
    dh = data_hash(x, mask)
    tr = Trainer(x, mask, seed, chunk_len)
    if init_model is not None:
        tr.model.load_state_dict(init_model.state_dict())
    state_path = train_state_path(out)
    wall_before = 0.0
    if resume:
        if not state_path.is_file():
            raise UserError(f"{state_path}: no training state to resume")
        s = load_train_state(state_path)
        if s.get("data_hash") != dh:
            raise UserError(f"{state_path}: made on other data (hash {s.get('data_hash')}, now {dh})")
        try:
            tr.load_state_dict(s)
        except (KeyError, TypeError, ValueError, RuntimeError, IndexError) as e:
            raise UserError(f"{state_path}: damaged training state ({type(e).__name__}: {str(e)[:80]})") from None
        wall_before = float(s.get("wall_s", 0.0))
    t_start = time.perf_counter()

    def save_state():
        atomic_torch_save({**tr.state_dict(), "data_hash": dh, "schedule": schedule,
                           "wall_s": wall_before + time.perf_counter() - t_start}, state_path)

    last_save = time.perf_counter()
    bar = tqdm(total=epochs, initial=tr.epoch, desc=out.stem, disable=not progress, mininterval=2.0)
    while tr.epoch < epochs:
        log = tr.train_epoch()
        bar.update(1)
        if tr.epoch % 10 == 0:
            bar.set_postfix(F=f"{log.loss:.4f}", rec=f"{log.recon:.5f}", kl1=f"{log.kl1:.3f}", kl2=f"{log.kl2:.3f}")
        if not np.isfinite(log.loss):
            raise UserError(f"training diverged (loss {log.loss}) at epoch {tr.epoch}")
        if time.perf_counter() - last_save > save_every_s:
            save_state(); last_save = time.perf_counter()
    bar.close()
    save_state()
    wall = wall_before + time.perf_counter() - t_start
    tr.model.eval()
    quality = evaluate_model(tr.model, seed=quality_seed)
    quality["bar_applies"] = info["data"] == PFSM  # the PFSM bar; Task 3 data has no PFSM
    last = tr.history[-1] if tr.history else {}
    meta = {"data": info["data"], "data_hash": dh, "data_info": info, "seed": int(seed), "epochs": tr.epoch,
            "schedule": schedule, "chunk_len": tr.L, "init": str(init) if init else None, "w_train": list(W_TRAIN), "lr": LR,
            "training_state": str(state_path.relative_to(ROOT)) if state_path.is_relative_to(ROOT) else str(state_path)}
    card = {"name": out.stem, "config": tr.model.config.to_dict(), **meta,
            "final_loss_terms": {k: last.get(k) for k in ("loss", "recon", "kl1", "kl2")},
            "loss_normalisation": "per step: recon = ||x - x_bar||^2 summed over 4 dims, KL summed over z units; "
                                  "logged as means over real steps; F = sum over steps",
            "wall_time_s": round(wall, 1), "quality": quality}
    save_checkpoint(out, tr.model, meta)
    atomic_write_json(card, card_path(out))
    return card
