"""The PV-RNN (docs/method.md, section 1): a small, readable PyTorch reference with plain autograd.

Two layers, indexed 0 = bottom (l = 1: 60 d, 2 z, tau 3) and 1 = top (l = 2: 30 d, 4 z,
tau 6), and a 4-D tanh output from the bottom layer. Every equation is one function below with
the equation in its docstring; ``PVRNN.forward`` composes them over time.

Choices (see docs/pvrnn.md, "The model"):

- Top-down and bottom-up connections use the PREVIOUS step's states, exactly as the equation
  in docs/method.md (``d^{l+1}_{t-1}`` and ``d^{l-1}_{t-1}``), so both layers update in parallel.
- The state before the first step is h = d = 0; at the true t = 0 the prior is N(0, 1).
- Loss normalisation: per step, recon = ||X_t - X_bar_t||^2 summed over the 4 dimensions, and
  KL summed over each layer's z units; F sums both over time steps (and over sequences in
  training). Logged figures are the per-step values or their means over steps.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import torch
from torch import nn


@dataclass
class PVRNNConfig:
    d_sizes: tuple[int, int] = (60, 30)  # (bottom l=1, top l=2)
    z_sizes: tuple[int, int] = (2, 4)
    taus: tuple[float, float] = (3.0, 6.0)
    out_dim: int = 4

    def to_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict) -> "PVRNNConfig":
        return cls(
            d_sizes=tuple(d["d_sizes"]), z_sizes=tuple(d["z_sizes"]),
            taus=tuple(float(t) for t in d["taus"]), out_dim=int(d["out_dim"]),
        )


# ---------------------------------------------------------------- the equations, one each


def prior(d_prev: torch.Tensor, w_mu: nn.Linear, w_sigma: nn.Linear, is_t0: torch.Tensor | None = None):
    """Prior p(z^l_t | d^l_{t-1}) = N(mu_p, sigma_p^2):

        mu_p = tanh(W d^l_{t-1} + b),  sigma_p = exp(W' d^l_{t-1} + b');  N(0, 1) at t = 0.

    ``is_t0`` (bool, shape (B,)) marks rows whose step is the true t = 0 of their sequence.
    """
    mu_p = torch.tanh(w_mu(d_prev))
    sigma_p = torch.exp(w_sigma(d_prev))
    if is_t0 is not None:
        m = is_t0[:, None]
        mu_p = torch.where(m, torch.zeros_like(mu_p), mu_p)
        sigma_p = torch.where(m, torch.ones_like(sigma_p), sigma_p)
    return mu_p, sigma_p


def posterior(a_mu: torch.Tensor, a_sigma: torch.Tensor):
    """Posterior q(z^l_t | A^l_t) = N(mu_q, sigma_q^2):  mu_q = tanh(A_mu),  sigma_q = exp(A_sigma)."""
    return torch.tanh(a_mu), torch.exp(a_sigma)


def sample_z(mu: torch.Tensor, sigma: torch.Tensor, eps: torch.Tensor) -> torch.Tensor:
    """Reparameterisation:  z = mu + sigma * eps,  eps ~ N(0, 1)."""
    return mu + sigma * eps


def kl_diag_gaussians(mu_q, sigma_q, mu_p, sigma_p) -> torch.Tensor:
    """KL(q || p) of diagonal Gaussians, summed over the last (z-unit) axis:

        KL = sum_i [ log(sigma_p,i / sigma_q,i) + (sigma_q,i^2 + (mu_q,i - mu_p,i)^2) / (2 sigma_p,i^2) - 1/2 ]
    """
    return (
        torch.log(sigma_p) - torch.log(sigma_q)
        + (sigma_q**2 + (mu_q - mu_p) ** 2) / (2.0 * sigma_p**2) - 0.5
    ).sum(-1)


def state_update(h_prev, d_prev, z, tau: float, w_dd: nn.Linear, w_zd: nn.Linear, other: list):
    """Leaky-integrator update of one layer l:

        h^l_t = (1 - 1/tau^l) h^l_{t-1} + (1/tau^l) ( W^{ll}_dd d^l_{t-1} + W^{ll}_zd z^l_t
                + W^{l,l+1}_dd d^{l+1}_{t-1} + W^{l,l-1}_dd d^{l-1}_{t-1} + b^l_h )
        d^l_t = tanh(h^l_t)

    ``w_dd`` carries the bias b^l_h; ``other`` is a list of (W^{l,l+-1}_dd, d^{l+-1}_{t-1}) pairs
    (the top layer has no layer above, the bottom no layer below).
    """
    drive = w_dd(d_prev) + w_zd(z)
    for w, d_other in other:
        drive = drive + w(d_other)
    h = (1.0 - 1.0 / tau) * h_prev + (1.0 / tau) * drive
    return h, torch.tanh(h)


def output(d1: torch.Tensor, w_out: nn.Linear) -> torch.Tensor:
    """Output from the bottom layer:  X_bar_t = tanh(W_out d^1_t + b_out)  (normalised joint units)."""
    return torch.tanh(w_out(d1))


def reconstruction_error(x: torch.Tensor, x_bar: torch.Tensor) -> torch.Tensor:
    """Per-step reconstruction error  ||X_t - X_bar_t||^2  (squared norm over the 4 dimensions)."""
    return ((x - x_bar) ** 2).sum(-1)


def free_energy(recon: torch.Tensor, kl: torch.Tensor, w, mask: torch.Tensor | None = None) -> torch.Tensor:
    """Free energy (the loss), summed over time steps (and any batch axes):

        F = sum_t [ ||X_t - X_bar_t||^2 + sum_l w^l KL( q(z^l_t) || p(z^l_t) ) ]

    ``recon`` (..., T), ``kl`` (..., T, 2) raw per layer [l1, l2], ``w`` the two meta-priors,
    ``mask`` (..., T) 1 on real steps, 0 on padding.
    """
    w = torch.as_tensor(w, dtype=kl.dtype)
    per_step = recon + (kl * w).sum(-1)
    if mask is not None:
        per_step = per_step * mask
    return per_step.sum()


# ---------------------------------------------------------------- the network


@dataclass
class State:
    """Recurrent state of both layers (index 0 bottom, 1 top), each (B, d_l)."""

    h: list = field(default_factory=list)
    d: list = field(default_factory=list)

    def detach(self) -> "State":
        return State([x.detach() for x in self.h], [x.detach() for x in self.d])


class PVRNN(nn.Module):
    def __init__(self, config: PVRNNConfig | None = None):
        super().__init__()
        self.config = c = config or PVRNNConfig()
        (D1, D2), (Z1, Z2) = c.d_sizes, c.z_sizes
        self.w_dd = nn.ModuleList([nn.Linear(D1, D1), nn.Linear(D2, D2)])  # bias = b^l_h
        self.w_zd = nn.ModuleList([nn.Linear(Z1, D1, bias=False), nn.Linear(Z2, D2, bias=False)])
        self.w_top_down = nn.Linear(D2, D1, bias=False)  # W^{1,2}_dd: top -> bottom
        self.w_bottom_up = nn.Linear(D1, D2, bias=False)  # W^{2,1}_dd: bottom -> top
        self.prior_mu = nn.ModuleList([nn.Linear(D1, Z1), nn.Linear(D2, Z2)])
        self.prior_sigma = nn.ModuleList([nn.Linear(D1, Z1), nn.Linear(D2, Z2)])
        self.w_out = nn.Linear(D1, c.out_dim)

    def zero_state(self, batch: int, dtype=torch.float32) -> State:
        return State(
            [torch.zeros(batch, n, dtype=dtype) for n in self.config.d_sizes],
            [torch.zeros(batch, n, dtype=dtype) for n in self.config.d_sizes],
        )

    def priors(self, state: State, is_t0=None):
        """Both layers' prior (mu_p, sigma_p) for the next step, from the previous d."""
        return [prior(state.d[l], self.prior_mu[l], self.prior_sigma[l], is_t0) for l in range(2)]

    def step(self, state: State, z: list) -> State:
        """One state update of both layers from the previous states and this step's z."""
        h1, d1 = state_update(state.h[0], state.d[0], z[0], self.config.taus[0], self.w_dd[0],
                              self.w_zd[0], [(self.w_top_down, state.d[1])])
        h2, d2 = state_update(state.h[1], state.d[1], z[1], self.config.taus[1], self.w_dd[1],
                              self.w_zd[1], [(self.w_bottom_up, state.d[0])])
        return State([h1, h2], [d1, d2])

    def _fused_updates(self, state: State, z: list, recurrence=None):
        """``state_update`` of both layers for all T steps, with the two layers' weights fused
        into one matrix so each step is one matmul (same equation, same previous-step inputs):

            [u^1_t | u^2_t] = [d^1_{t-1} | d^2_{t-1}] @ [[W11, W21], [W12, W22]]^T + [W^{11}_zd z^1_t + b^1 | W^{22}_zd z^2_t + b^2]
            h_t = (1 - 1/tau) h_{t-1} + u_t / tau,   d_t = tanh(h_t)
        ``recurrence(zin, Wt, leak, h, d) -> (d of every step, last h)`` replaces the loop below
        (``fast_bptt.fused_recurrence`` in full-BPTT training).
        Returns ([d^1 (B, T, D1), d^2 (B, T, D2)], final State)."""
        D1, D2 = self.config.d_sizes
        tau = torch.cat([torch.full((D1,), self.config.taus[0]), torch.full((D2,), self.config.taus[1])]).to(z[0].dtype)
        W = torch.cat([torch.cat([self.w_dd[0].weight, self.w_top_down.weight], 1),
                       torch.cat([self.w_bottom_up.weight, self.w_dd[1].weight], 1)], 0)  # (D1+D2, D1+D2)
        zin = torch.cat([self.w_zd[0](z[0]) + self.w_dd[0].bias, self.w_zd[1](z[1]) + self.w_dd[1].bias], -1)
        zin = zin / tau  # (B, T, D1+D2)
        Wt = (W / tau[:, None]).t()
        leak = 1.0 - 1.0 / tau
        h = torch.cat(state.h, -1); d = torch.cat(state.d, -1)
        if recurrence is not None:
            dall, h = recurrence(zin, Wt, leak, h, d)
            d = dall[:, -1]
        else:
            ds = []
            for zin_t in zin.transpose(0, 1).unbind(0):  # unbind: cheap backward (no per-step zero fill)
                h = torch.addmm(zin_t, d, Wt) + leak * h
                d = torch.tanh(h)
                ds.append(d)
            dall = torch.stack(ds, 1)
        return [dall[..., :D1], dall[..., D1:]], State([h[:, :D1], h[:, D1:]], [d[:, :D1], d[:, D1:]])

    def forward(self, a_mu: list, a_sigma: list, eps: list | None = None, state0: State | None = None,
                t0: torch.Tensor | bool = True, recurrence=None):
        """Posterior pass over T steps.

        a_mu, a_sigma, eps: per layer, tensors (B, T, z_l) (eps None = zeros: z = mu_q).
        state0: state before the first step (default zeros). t0: whether the first step is the
        true t = 0 (unit-Gaussian prior), a bool or a (B,) bool tensor.
        Returns a dict: x_bar (B, T, 4), kl (B, T, 2) raw per layer, d1 (B, T, D1), d2 (B, T, D2),
        mu_p / sigma_p / mu_q / sigma_q (per layer, (B, T, z_l)), state (the final State).

        The posterior and z do not depend on the state, so they are computed for all steps at
        once; only the state update loops over time; priors, KL and outputs are then computed
        for all steps from the stacked states (the same equations, fewer interpreter calls).
        """
        B, T = a_mu[0].shape[:2]
        state = state0 if state0 is not None else self.zero_state(B, a_mu[0].dtype)
        if not torch.is_tensor(t0):
            t0 = torch.full((B,), bool(t0))
        post = [posterior(a_mu[l], a_sigma[l]) for l in range(2)]
        z = [sample_z(m, s, eps[l] if eps is not None else torch.zeros_like(m)) for l, (m, s) in enumerate(post)]
        d_prev = [state.d[0], state.d[1]]
        d, state = self._fused_updates(state, z, recurrence)
        mu_p, sigma_p, kls = [], [], []
        for l in range(2):
            prev = torch.cat([d_prev[l][:, None], d[l][:, :-1]], 1)  # d^l_{t-1} for t = 0..T-1
            m, s = prior(prev, self.prior_mu[l], self.prior_sigma[l])
            first = t0[:, None, None] & (torch.arange(T) == 0)[None, :, None]
            m = torch.where(first, torch.zeros_like(m), m)
            s = torch.where(first, torch.ones_like(s), s)
            mu_p.append(m); sigma_p.append(s)
            kls.append(kl_diag_gaussians(post[l][0], post[l][1], m, s))
        return {
            "x_bar": output(d[0], self.w_out), "kl": torch.stack(kls, -1), "d1": d[0], "d2": d[1],
            "mu_p": mu_p, "sigma_p": sigma_p, "mu_q": [p[0] for p in post], "sigma_q": [p[1] for p in post],
            "state": state,
        }

    @torch.no_grad()
    def generate(self, n_steps: int, seed: int = 0, state0: State | None = None, t0: bool = True,
                 sample: bool = True) -> dict:
        """Free generation from the prior, no observations: z ~ p(z_t | d_{t-1}) (seeded), or
        z = mu_p when ``sample`` is False. Returns x_bar (n_steps, 4), d1, d2 as numpy, final state."""
        g = torch.Generator().manual_seed(int(seed))
        dtype = next(self.parameters()).dtype
        state = state0 if state0 is not None else self.zero_state(1, dtype)
        xs, d1s, d2s = [], [], []
        for t in range(n_steps):
            pri = self.priors(state, torch.tensor([t == 0 and t0]))
            z = [sample_z(m, s, torch.randn(m.shape, generator=g, dtype=dtype) if sample else torch.zeros_like(m))
                 for m, s in pri]
            state = self.step(state, z)
            xs.append(output(state.d[0], self.w_out)[0]); d1s.append(state.d[0][0]); d2s.append(state.d[1][0])
        return {"x_bar": torch.stack(xs).numpy(), "d1": torch.stack(d1s).numpy(),
                "d2": torch.stack(d2s).numpy(), "state": state}


def init_weights(model: PVRNN, seed: int) -> PVRNN:
    """Deterministic initialisation from ``seed`` (PyTorch default Linear init)."""
    g = torch.Generator().manual_seed(int(seed))
    for p in model.parameters():
        bound = 1.0 / math.sqrt(p.shape[-1]) if p.dim() > 1 else 0.1
        with torch.no_grad():
            p.uniform_(-bound, bound, generator=g)
    return model
