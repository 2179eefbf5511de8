"""Online error regression (ER, docs/method.md, section 2): one call per network step.

``ErrorRegression(model, params).step(x_t, w) -> ERResult`` (``params``: ``InferenceParams``):

1. the newest observation enters a sliding window of the last ``window`` (T_W = 100) steps;
   the window grows from the true t = 0 (unit-Gaussian prior at its first step) until full;
2. when the window slides, its start state is carried forward: the state after the old
   window's first step in the previous step's final posterior pass;
3. the new step's A is initialised from its prior (A_mu = atanh(mu_p), A_sigma = log sigma_p),
   computed from the previous pass's last state; its reparameterisation noise eps is drawn
   once from the seeded generator and kept while the step is in the window (so F is a
   deterministic function of A within a step);
4. weights frozen; only the window's A are optimised by Adam, moments reset each step, on the
   window's free energy F (model.free_energy) with meta-prior ``w`` on both layers; Adam is
   not monotone, so if the last iterate is worse than the best one seen, the best is kept;
   with ``[inference] precision_weighted`` the reconstruction term of F is weighted per joint
   by the sensory precision (``set_joint_weights``, ``pvrnn.precision``; off: the study's F);
5. after the iterations the prior runs past the window with z = the prior mean; its first
   output is the prediction (the next motor target), ``n_predict`` outputs if asked.

``BatchedErrorRegression([er, ...]).step(xs, ws)`` steps B of them in lockstep with one
batched fast-path call (``fast.optimise_batch``); each gets exactly its results alone.

Backends: ``"fast"`` (numba, fast.py) and ``"reference"`` (PyTorch autograd on model.py,
float64; only the window's h states, which ``PVRNN.forward`` does not return, are recomputed
with the fast forward). They compute the same thing; tests check they agree.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import torch

from torobo_sim import numerics
from torobo_sim.errors import UserError
from torobo_sim.params import PRECISION_NAMES, InferenceParams
from torobo_sim.pvrnn.model import State, free_energy, reconstruction_error



class Numerics(NamedTuple):
    """What a name of ``InferenceParams.precision`` makes the fast path compute: the kernels'
    float type, and whether float64 takes exp from the polynomial ``fast._exp64`` (not libm)."""

    dtype: type
    fast_exp: bool = False


# The fast path's numerics (docs/fast_path.md, "float32" and "float64 with a polynomial exp"), by
# the names of ``InferenceParams.precision``: float64 is the reference numerics every shipped
# result was made with; float32 and float64-fastexp are faster and agree with it within the
# tolerances stated there (against autograd), their whole runs judged by the agreement rule.
PRECISIONS = dict(zip(PRECISION_NAMES, (Numerics(np.float64), Numerics(np.float32), Numerics(np.float64, True))))
A_MU_CLIP = 0.999999


@dataclass
class ERResult:
    recon_window: np.ndarray  # (T, 4) posterior reconstruction of the window
    recon_error: float  # newest step's ||x - x_bar||^2
    recon_error_avg: float  # E_r: window mean of ||x - x_bar||^2
    recon_error_avg_pre: float  # E_r of the window as it stood before this step's iterations
    kl: np.ndarray  # (2,) raw KL per layer at the newest step [l1 bottom, l2 top]
    kl_window: np.ndarray  # (2,) window mean of the raw KL per layer
    prediction: np.ndarray  # (n_predict, 4) prior rollout past the window, normalised
    d_l1: np.ndarray  # (D1,) newest step's posterior deterministic state, bottom
    d_l2: np.ndarray  # (D2,) newest step's posterior deterministic state, top
    free_energy_before: float  # window F before the iterations
    free_energy_after: float  # window F after the iterations
    w: float  # meta-prior used for this step
    t: int  # index of this step since the start of the run


def split_a(a: np.ndarray, z_sizes):
    """Packed (T, 2*Z1 + 2*Z2) -> ([A_mu^1, A_mu^2], [A_sigma^1, A_sigma^2]) views."""
    Z1, Z2 = z_sizes
    return [a[..., :Z1], a[..., 2 * Z1:2 * Z1 + Z2]], [a[..., Z1:2 * Z1], a[..., 2 * Z1 + Z2:]]


def weighted_reconstruction_error(x: torch.Tensor, x_bar: torch.Tensor, pw: torch.Tensor) -> torch.Tensor:
    """Per-step precision-weighted reconstruction error  sum_i pi_i (X_t,i - X_bar_t,i)^2
    (``pvrnn.precision``; ``pw`` the (4,) joint precisions pi)."""
    return ((x - x_bar) ** 2 * pw).sum(-1)


def reference_window(model, a, eps, x, state0, t0, w, pw=None):
    """Autograd reference of the window's F: returns (F tensor, forward dict). ``a`` a torch
    tensor (T, n_a), ``eps`` (T, Z1+Z2), ``x`` (T, 4), ``state0`` (h1, d1, h2, d2); ``pw``:
    None (the study's F) or the (4,) joint precisions weighting its reconstruction term
    (``weighted_reconstruction_error``)."""
    Z1, Z2 = model.config.z_sizes
    mus, sigmas = split_a(a[None], (Z1, Z2))
    e = [eps[None, :, :Z1], eps[None, :, Z1:]]
    h1, d1, h2, d2 = (torch.as_tensor(s, dtype=a.dtype)[None] for s in state0)
    out = model(mus, sigmas, e, state0=State([h1, h2], [d1, d2]), t0=bool(t0))
    if pw is None:
        recon = reconstruction_error(x[None], out["x_bar"])
    else:
        recon = weighted_reconstruction_error(x[None], out["x_bar"], torch.as_tensor(pw, dtype=a.dtype))
    return free_energy(recon, out["kl"], w), out


def reference_loss_and_grad(model, a, eps, x, state0, t0, w, pw=None):
    """(F, dF/da) with plain autograd, float64 numpy in and out (``pw`` as ``reference_window``'s)."""
    at = torch.tensor(a, dtype=torch.float64, requires_grad=True)
    F, _ = reference_window(model, at, torch.as_tensor(eps, dtype=torch.float64),
                            torch.as_tensor(x, dtype=torch.float64), state0, t0, w, pw)
    F.backward()
    return float(F.detach()), at.grad.numpy().copy()


class ErrorRegression:
    """Error regression on one model (module docstring). ``params``: the task's
    ``[inference]`` (window T_W, iterations, Adam's lr, precision), passed down whole."""

    def __init__(self, model, params: InferenceParams, seed: int = 0, n_predict: int = 1, backend: str = "fast",
                 sample: bool = True):
        if not isinstance(params, InferenceParams):
            raise TypeError(f"ErrorRegression: params must be InferenceParams, got {type(params).__name__}")
        window, iterations, lr, precision = params.window, params.iterations, params.lr, params.precision
        if backend not in ("fast", "reference"):
            raise UserError(f"unknown ER backend {backend!r}: expected fast or reference")
        if backend == "reference" and precision != "float64":
            raise UserError(f"ER precision {precision!r}: the reference backend is float64 only")
        if n_predict < 1:
            raise UserError(f"bad ER settings: n_predict {n_predict}")
        self.params = params
        self.model = copy.deepcopy(model).double().eval()
        for p in self.model.parameters():
            p.requires_grad_(False)
        from torobo_sim.pvrnn.fast import FastWindow, Weights

        self.fw = Weights.from_model(self.model)
        self.fast = FastWindow(self.model, window, *PRECISIONS[precision]) if backend == "fast" else None
        self.precision = precision
        c = self.model.config
        self.Z1, self.Z2 = c.z_sizes
        self.window, self.iterations, self.lr = int(window), int(iterations), float(lr)
        self.n_predict, self.backend, self.sample = int(n_predict), backend, bool(sample)
        self.seed = int(seed)
        self.rng = np.random.default_rng(seed)
        n_a = 2 * (self.Z1 + self.Z2)
        self.a = np.zeros((window, n_a)); self.eps = np.zeros((window, self.Z1 + self.Z2))
        self.x = np.zeros((window, c.out_dim))
        self.T = 0
        self.t = 0
        zero = (np.zeros(c.d_sizes[0]), np.zeros(c.d_sizes[0]), np.zeros(c.d_sizes[1]), np.zeros(c.d_sizes[1]))
        self._e_r_pre = None  # E_r before ER (reference backend)
        self.state0, self.t0 = zero, True  # state before the window's first step
        self.first_state = zero  # state after the window's first step (last pass)
        self.last_state = zero  # state after the window's last step (last pass)
        self.joint_weights = None  # None: the study's F; else the (4,) precisions weighting its reconstruction term

    def set_joint_weights(self, pw) -> None:
        """Weight the reconstruction term of F per joint by ``pw`` (4,) from the next step on
        (precision-weighted ER, ``pvrnn.precision``); None: the study's F."""
        self.joint_weights = None if pw is None else np.array(pw, dtype=np.float64).reshape(self.fw.O)

    def window_observations(self) -> np.ndarray:
        """The window's X (T, 4) as it stands."""
        return self.x[:self.T]

    # -------------------------------------------------------------- pieces

    def _prior_params(self, d):
        """model.prior of each layer from its previous d (a list per layer) -> [(mu_p, sigma_p), ...]."""
        out = []
        for lw, dl in zip(self.fw.layers, d):
            Z = lw.p.shape[0] // 2
            r = lw.P @ dl + lw.p
            out.append((np.tanh(r[:Z]), numerics.exp(r[Z:])))  # numerics: the same bits on every CPU
        return out

    def _new_a(self) -> np.ndarray:
        """A of the newest step from its prior (unit Gaussian at the true t = 0)."""
        if self.T == 0 and self.t0:
            return np.zeros(self.a.shape[1])
        at = lambda m: numerics.arctanh(np.clip(m, -A_MU_CLIP, A_MU_CLIP))  # noqa: E731
        prior = self._prior_params([self.last_state[1], self.last_state[3]])
        return np.concatenate([v for m, s in prior for v in (at(m), numerics.log(s))])

    def prior_rollout(self, state, n: int) -> np.ndarray:
        """Run the prior past the window with z = mu_p for ``n`` steps -> outputs (n, 4)."""
        fw = self.fw
        h, d = [state[0].copy(), state[2].copy()], [state[1].copy(), state[3].copy()]
        out = np.zeros((n, fw.O))
        for k in range(n):
            prior = self._prior_params(d)
            u = [lw.W @ np.concatenate([d[l], prior[l][0], d[1 - l]]) + lw.b for l, lw in enumerate(fw.layers)]
            h = [(1 - 1 / lw.tau) * h[l] + u[l] / lw.tau for l, lw in enumerate(fw.layers)]
            d = [np.tanh(hl) for hl in h]
            out[k] = np.tanh(fw.Wo @ d[0] + fw.bo)
        return out

    def _window_error(self, w) -> float:
        """E_r of the window's current A (the new step's A from its prior), before ER
        (reference backend; the fast path returns it from its first pass)."""
        T, a, eps, x = self.T, self.a[:self.T], self.eps[:self.T], self.x[:self.T]
        with torch.no_grad():
            _, out = reference_window(self.model, torch.as_tensor(a), torch.as_tensor(eps), torch.as_tensor(x),
                                      self.state0, self.t0, (w, w))
            return float(reconstruction_error(torch.as_tensor(x), out["x_bar"][0]).mean())

    def _optimise(self, w):
        """Run the iterations; returns (F0, F1, x_bar, rec, kl, h1, d1, h2, d2) of the final pass."""
        T, a, eps, x = self.T, self.a[:self.T], self.eps[:self.T], self.x[:self.T]
        ww = (w, w)
        if self.fast is not None:
            *problem, pw = self.fast_problem(w)
            return self.fast_outputs(*self.fast.optimise(*problem, self.iterations, self.lr, pw=pw))
        pw = self.joint_weights
        at = torch.tensor(a, requires_grad=True)
        et, xt = torch.as_tensor(eps), torch.as_tensor(x)
        opt = torch.optim.Adam([at], lr=self.lr)
        F0, Fbest, best = None, np.inf, None
        for _ in range(self.iterations):
            opt.zero_grad()
            F, _ = reference_window(self.model, at, et, xt, self.state0, self.t0, ww, pw)
            F0 = float(F.detach()) if F0 is None else F0
            if float(F.detach()) < Fbest:
                Fbest, best = float(F.detach()), at.detach().clone()
            F.backward()
            opt.step()
        with torch.no_grad():
            F, out = reference_window(self.model, at, et, xt, self.state0, self.t0, ww, pw)
            if best is not None and float(F) > Fbest:  # keep the best iterate (as the fast path)
                at.copy_(best)
                F, out = reference_window(self.model, at, et, xt, self.state0, self.t0, ww, pw)
        a[:] = at.detach().numpy()
        F1 = float(F)
        rec = reconstruction_error(xt, out["x_bar"][0]).numpy()
        h1, d1, h2, d2 = self._states_numpy(a, eps, T)
        return (F1 if F0 is None else F0, F1, out["x_bar"][0].numpy().copy(), rec, out["kl"][0].numpy().copy(),
                h1, d1, h2, d2)

    def _states_numpy(self, a, eps, T):
        """h and d of both layers over the window (reference backend) via the fast forward."""
        from torobo_sim.pvrnn.fast import Buffers, _forward, make_window

        b = Buffers.allocate(self.fw, T)
        _forward(self.fw, b, make_window(a, eps, self.x[:T], self.state0, self.t0, (0.0, 0.0)))
        (h1, d1), (h2, d2) = ((lb.h[:, :lw.b.shape[0]], lb.d[:, :lw.b.shape[0]]) for lb, lw in zip(b.layers, self.fw.layers))
        return h1, d1, h2, d2

    # -------------------------------------------------------------- the step

    def step(self, x_t, w: float) -> ERResult:
        w = float(w)
        self.begin(x_t)
        if self.fast is None:  # E_r before ER (the fast path keeps it from its first pass)
            self._e_r_pre = self._window_error(w)
        return self.finish(w, *self._optimise(w))

    def begin(self, x_t):
        """Steps 1-3: the window takes X_t (sliding when full), the new step's A from its prior
        and its eps from the generator."""
        x_t = np.asarray(x_t, dtype=np.float64).reshape(-1)
        if x_t.shape != (self.fw.O,) or not np.isfinite(x_t).all():
            raise UserError(f"ER observation must be a finite ({self.fw.O},) vector, got {x_t!r}")
        if self.T == self.window:  # slide: carry the state after the old first step forward
            self.state0, self.t0 = self.first_state, False
            for arr in (self.a, self.eps, self.x):
                arr[:-1] = arr[1:].copy()
            self.T -= 1
        i = self.T
        self.a[i] = self._new_a()
        self.eps[i] = self.rng.standard_normal(self.Z1 + self.Z2) if self.sample else 0.0
        self.x[i] = x_t
        self.T += 1

    def fast_problem(self, w: float):
        """This step's problem for the fast path: (a, eps, x, state0, t0, (w, w), joint weights)."""
        T = self.T
        return self.a[:T], self.eps[:T], self.x[:T], self.state0, self.t0, (w, w), self.joint_weights

    def fast_outputs(self, F0, F1):
        """(F0, F1, x_bar, rec, kl, h1, d1, h2, d2) of the fast path's final pass."""
        T, b = self.T, self.fast.buf
        copy = lambda v: np.array(v[:T], dtype=np.float64)  # noqa: E731 - handed on in the results
        view = lambda v: np.asarray(v[:T], dtype=np.float64)  # noqa: E731 - read by finish (float32: converted)
        (h1, d1), (h2, d2) = ((view(lb.h[:, :lw.b.shape[0]]), view(lb.d[:, :lw.b.shape[0]]))
                              for lb, lw in zip(b.layers, self.fast.fw.layers))
        return F0, F1, copy(b.xb), copy(b.rec), copy(b.kl), h1, d1, h2, d2

    def finish(self, w: float, F0, F1, xb, rec, kl, h1, d1, h2, d2) -> ERResult:
        """Steps 4-5 after the iterations: the carried states, the prior's prediction, the result."""
        e_r_pre = self._e_r_pre if self.fast is None else float(np.asarray(self.fast.buf.rec0[:self.T], dtype=np.float64).mean())
        T = self.T
        self.first_state = (h1[0].copy(), d1[0].copy(), h2[0].copy(), d2[0].copy())
        self.last_state = (h1[T - 1].copy(), d1[T - 1].copy(), h2[T - 1].copy(), d2[T - 1].copy())
        pred = self.prior_rollout(self.last_state, self.n_predict)
        res = ERResult(recon_window=xb, recon_error=float(rec[-1]), recon_error_avg=float(rec.mean()),
                       recon_error_avg_pre=e_r_pre,
                       kl=kl[-1].copy(), kl_window=kl.mean(0), prediction=pred,
                       d_l1=self.last_state[1].copy(), d_l2=self.last_state[3].copy(),
                       free_energy_before=float(F0), free_energy_after=float(F1), w=float(w), t=self.t)
        self.t += 1
        return res

    def load_weights(self, state: dict) -> None:
        """Replace the model's weights (``state``: state_dict names, e.g. online adaptation's,
        ``pvrnn.adapt``) from the next step on: the torch model and both fast-path layouts."""
        from torobo_sim.pvrnn.fast import Weights

        with torch.no_grad():
            for name, p in self.model.named_parameters():
                p.copy_(torch.as_tensor(state[name], dtype=p.dtype))
        self.fw = Weights.from_model(self.model)
        if self.fast is not None:
            self.fast.load_model(self.model)


class BatchedErrorRegression:
    """B ``ErrorRegression``s (fast backend, models of one configuration, one window length and
    iteration count) stepped in lockstep: one batched fast-path call per step
    (``fast.optimise_batch``). Each one's results are exactly those of stepping it alone."""

    def __init__(self, ers: list):
        ers = list(ers)
        if not ers or any(er.fast is None for er in ers):
            raise UserError("batched ER needs one or more ErrorRegressions on the fast backend")
        if len({(er.window, er.iterations, er.precision) for er in ers}) > 1:
            raise UserError("batched ER: all problems need one window length, iteration count and precision")
        self.ers = ers
        self.iterations = ers[0].iterations

    def step(self, xs, ws) -> list:
        """ER on each problem's X_t under its w -> one ERResult per problem."""
        from torobo_sim.pvrnn.fast import optimise_batch

        if len(xs) != len(self.ers) or len(ws) != len(self.ers):
            raise UserError(f"batched ER: {len(self.ers)} problems, got {len(xs)} observations and {len(ws)} w")
        ws = [float(w) for w in ws]
        for er, x in zip(self.ers, xs):
            er.begin(x)
        F = optimise_batch([er.fast for er in self.ers], [er.fast_problem(w) for er, w in zip(self.ers, ws)],
                           self.iterations, [er.lr for er in self.ers])
        return [er.finish(w, *er.fast_outputs(f0, f1)) for er, w, (f0, f1) in zip(self.ers, ws, F)]
