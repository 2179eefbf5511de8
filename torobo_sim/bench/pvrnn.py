"""``torobo-sim bench pvrnn``: ER iteration cost (eager vs fast), ER step, 4 models, training epochs.

All on one thread (torch.set_num_threads(1)), medians over repeats, measured side by side in
one run. Figures:

- ``eager_stepwise_ms``: one ER iteration (forward + backward w.r.t. A) over a 100-step window
  with plain eager PyTorch, step by step through the named equation functions (the naive loop);
- ``eager_reference_ms``: the same with ``PVRNN.forward`` (the reference: posterior/prior/KL/
  output vectorised over time, one fused matmul per step);
- ``fast_ms``: one iteration of the numba path (forward + backward + Adam), inside the ER loop,
  in float32 (``fast_precision``; ``[inference] precision = "float32"``), and
  ``fast_float64_ms`` the same in float64 (the default, the reference numerics), and
  ``fast_float64_fastexp_ms`` in float64 with the polynomial exp (``precision =
  "float64-fastexp"``), all three side by side;
- ``storage``: how the float64 kernels store the shipped model's weight matrices on this core
  (``chosen``, by ``fast.compact_is_faster``: the same bits either way), the probe's time ratio
  of float64 over float32 storage (``probe_float64_over_float32``, ``fast.storage_ratio``), the
  same ratio for whole float64 ER iterations, paired and alternated
  (``iteration_float64_over_float32``), and whether the chosen storage is the faster one there
  (``chosen_is_faster``);
- ``er_step_ms``: one ``ErrorRegression.step`` at the default settings (float64), window full,
  and ``er_step_float32_ms`` the same in float32;
- ``four_models_step_ms``: one step of 4 models (sequential, one core) and the steps/s it allows;
- ``batched_step_ms``: one lockstep ER step of B = 1, 4, 8 problems in one batched call
  (``BatchedErrorRegression``: the shipped models cycled, seed b each, window full, the default
  iterations, float32 like ``fast_ms``), ``batched_ratio_to_1`` each over B = 1,
  ``batched_ms_per_problem``;
- ``roofline``: the ER iteration against this core's probed FMA peak (``bench/roofline.py``):
  the multiply-adds of one iteration counted from the model's sizes, and per precision the
  probed peak, the achieved GFLOP/s and its fraction of the peak; the CPU and numba's target;
- ``profile``: per precision, each block's share of an ER iteration (``bench/kernel_profile.py``:
  the blocks timed with the CPU's counter inside one compiled loop), and the shares of the
  sequential recurrence (forward and backward), the time-parallel blocks and Adam;
- ``train_epoch_s``: one training epoch on 10 x 4,000 steps, default scheme and full BPTT, and
  what the paper's 50,000 epochs would cost at each rate.
"""

from __future__ import annotations

import time

import numpy as np
import torch

FAST = "float32"  # the precision of ``fast_ms`` and the batched figures


def _inference(precision: str):
    """The default task's ER settings (``[inference]``) in ``precision``: what a run uses."""
    from torobo_sim.env.task import default_task

    return default_task().inference.replace(precision=precision)


def _median_time(fn, repeats: int, warmup: int = 1) -> float:
    for _ in range(warmup):
        fn()
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts))


def _model():
    from torobo_sim.paths import MODELS_DIR
    from torobo_sim.pvrnn.checkpoint import load_model
    from torobo_sim.pvrnn.model import PVRNN, init_weights

    p = MODELS_DIR / "pfsm_seed0.pt"
    if p.is_file():
        return load_model(p)[0], p.name
    return init_weights(PVRNN(), 0).eval(), "random weights"


def _stepwise_loss(model, a, eps, x, state0):
    """Naive eager ER loss: one call per equation per step (what plain PyTorch code does)."""
    from torobo_sim.pvrnn import model as M
    from torobo_sim.pvrnn.inference import split_a

    mus, sgs = split_a(a, model.config.z_sizes)
    st = M.State([torch.as_tensor(state0[0])[None], torch.as_tensor(state0[2])[None]],
                 [torch.as_tensor(state0[1])[None], torch.as_tensor(state0[3])[None]])
    Z1 = model.config.z_sizes[0]
    e = [eps[:, :Z1], eps[:, Z1:]]
    F = 0.0
    for t in range(a.shape[0]):
        pri = model.priors(st)
        z, kl = [], 0.0
        for l in range(2):
            mq, sq = M.posterior(mus[l][t:t + 1], sgs[l][t:t + 1])
            z.append(M.sample_z(mq, sq, e[l][t:t + 1]))
            kl = kl + M.kl_diag_gaussians(mq, sq, *pri[l]).sum()
        st = model.step(st, z)
        F = F + M.reconstruction_error(x[t:t + 1], M.output(st.d[0], model.w_out)).sum() + kl
    return F


def _batched_steps(obs, T: int, repeats: int, precision: str) -> dict:
    """One batched ER step of B = 1, 4, 8 problems (window full), medians."""
    from torobo_sim.paths import MODELS_DIR
    from torobo_sim.pvrnn.checkpoint import load_model
    from torobo_sim.pvrnn.inference import BatchedErrorRegression, ErrorRegression

    shipped = sorted(MODELS_DIR.glob("pfsm_seed*.pt"))
    models = [load_model(p)[0] for p in shipped] or [_model()[0]]
    out = {"batched_step_ms": {}, "batched_ratio_to_1": {}, "batched_ms_per_problem": {}}
    for B in (1, 4, 8):
        settings = _inference(precision)
        ber = BatchedErrorRegression([ErrorRegression(models[b % len(models)], settings, seed=b) for b in range(B)])
        t_idx = [0]

        def step():
            ber.step([obs[(t_idx[0] + b) % len(obs)] for b in range(B)], [1.0] * B)
            t_idx[0] += 1

        for _ in range(T):  # fill the window
            step()
        out["batched_step_ms"][str(B)] = 1e3 * _median_time(step, repeats)
    for b, ms in out["batched_step_ms"].items():
        out["batched_ratio_to_1"][b] = ms / out["batched_step_ms"]["1"]
        out["batched_ms_per_problem"][b] = ms / int(b)
    return out


def _storage(m64, T: int, fast_iters, repeats: int) -> dict:
    """The float64 weight storage ``FastWindow`` chooses here, the probe's ratio, and whole ER
    iterations with each storage, alternated (which goes first flips from pair to pair), as the
    median of the paired time ratios."""
    from torobo_sim.pvrnn import fast

    windows = []
    for compact in (True, False):  # float32 storage, then float64
        w = fast.FastWindow(m64, T)
        w.fw = fast.Weights.from_model(m64, np.float64, compact=compact)
        windows.append(fast_iters(w))
    for go in windows:
        go()
    ratios = []
    for k in range(repeats):
        s = [0.0, 0.0]
        for i in ((0, 1) if k % 2 == 0 else (1, 0)):
            t = time.perf_counter()
            windows[i]()
            s[i] = time.perf_counter() - t
        ratios.append(s[1] / s[0])
    chosen = np.dtype(fast.FastWindow(m64, T).fw.storage).name
    iteration = float(np.median(ratios))
    return {"chosen": chosen, "probe_float64_over_float32": fast.storage_ratio(m64),
            "iteration_float64_over_float32": iteration,
            "chosen_is_faster": (chosen == "float64") == (iteration < 1.0)}


def _roofline(config, T: int, iteration_ms: dict) -> dict:
    """The ER iteration against this core's probed FMA peak (``bench.roofline``), per precision,
    measured right after the iterations themselves."""
    from torobo_sim.bench import roofline
    from torobo_sim.pvrnn.inference import PRECISIONS

    macs = roofline.er_iteration_macs(config, T)
    out = {"cpu": roofline.cpu(), "macs_per_iteration": macs["total"]}
    peaks = {}  # one probe per float type (float64-fastexp is measured against float64's peak)
    for prec, ms in iteration_ms.items():
        dtype = PRECISIONS[prec].dtype
        peak = peaks[dtype] = peaks.get(dtype) or roofline.fma_peak(dtype)
        out[prec] = {"peak_gflops": peak["peak_gflops"], "probe_accumulators": peak["accumulators"],
                     "probe_width_bits": peak["width_bits"], "mul_add_roof_gflops": peak["mul_add_gflops"],
                     **roofline.efficiency(macs["total"], ms / 1e3, peak["peak_gflops"], peak["mul_add_gflops"])}
    return out


def run(quick: bool = False) -> dict:
    from torobo_sim.bench import kernel_profile
    from torobo_sim.motion.primitives import generate_pfsm_dataset, render_cycles, sample_pfsm
    from torobo_sim.pvrnn.fast import FastWindow
    from torobo_sim.pvrnn.inference import PRECISIONS, ErrorRegression, reference_window
    from torobo_sim.pvrnn.train import Trainer

    torch.set_num_threads(1)
    rep = 3 if quick else 11
    model, model_name = _model()
    m64 = model.double()
    rng = np.random.default_rng(0)
    settings = _inference("float64")
    T = settings.window
    a = rng.normal(0, 0.3, (T, 12)); eps = rng.normal(size=(T, 6))
    x = render_cycles(sample_pfsm(5, rng))[:T]
    st = [np.zeros(60), np.zeros(60), np.zeros(30), np.zeros(30)]
    xt, et = torch.as_tensor(x), torch.as_tensor(eps)

    def eager_ref():
        at = torch.tensor(a, requires_grad=True)
        F, _ = reference_window(m64, at, et, xt, st, False, (1.0, 1.0))
        F.backward()

    def eager_step():
        at = torch.tensor(a, requires_grad=True)
        _stepwise_loss(m64, at, et, xt, st).backward()

    n_it = 50
    aa = a.copy()

    def fast_iters(fast):
        def go():
            aa[:] = a
            fast.optimise(aa, eps, x, st, False, (1.0, 1.0), n_it, settings.lr)
        return go

    res = {"model": model_name, "window": T, "fast_precision": FAST}
    res["eager_stepwise_ms"] = 1e3 * _median_time(eager_step, max(3, rep // 3))
    res["eager_reference_ms"] = 1e3 * _median_time(eager_ref, rep)
    for prec, key in ((FAST, "fast_ms"), ("float64", "fast_float64_ms"),
                      ("float64-fastexp", "fast_float64_fastexp_ms")):  # side by side
        res[key] = 1e3 * _median_time(fast_iters(FastWindow(m64, T, *PRECISIONS[prec])), rep) / n_it
    res["storage"] = _storage(m64, T, fast_iters, rep)
    res["ratio_float64_over_fast"] = res["fast_float64_ms"] / res["fast_ms"]
    res["ratio_float64_over_fastexp"] = res["fast_float64_ms"] / res["fast_float64_fastexp_ms"]
    res["roofline"] = _roofline(model.config, T, {"float64": res["fast_float64_ms"], "float32": res["fast_ms"],
                                                  "float64-fastexp": res["fast_float64_fastexp_ms"]})
    res["profile"] = {prec: kernel_profile.profile(FastWindow(m64, T, *PRECISIONS[prec]), a, eps, x, st,
                                                   repeats=3 if quick else 11)
                      for prec in ("float64", "float32")}
    res["ratio_stepwise_over_fast"] = res["eager_stepwise_ms"] / res["fast_ms"]
    res["ratio_reference_over_fast"] = res["eager_reference_ms"] / res["fast_ms"]

    # ER steps at the default iterations, window full, on PFSM observations
    obs = render_cycles(sample_pfsm(12, np.random.default_rng(1)))
    ers = [ErrorRegression(model, settings, seed=k) for k in range(4)]
    er32 = ErrorRegression(model, _inference(FAST), seed=0)
    for t in range(T):
        for er in ers + [er32]:
            er.step(obs[t], 1.0)
    t_idx = [T]

    def er_step(er):
        def go():
            er.step(obs[t_idx[0] % len(obs)], 1.0); t_idx[0] += 1
        return go

    def four_steps():
        for er in ers:
            er.step(obs[t_idx[0] % len(obs)], 1.0)
        t_idx[0] += 1

    res["er_iterations"] = settings.iterations
    res["er_step_ms"] = 1e3 * _median_time(er_step(ers[0]), 10 if quick else 40)
    res["er_step_float32_ms"] = 1e3 * _median_time(er_step(er32), 10 if quick else 40)
    res["four_models_step_ms"] = 1e3 * _median_time(four_steps, 5 if quick else 20)
    res["four_models_steps_per_s"] = 1e3 / res["four_models_step_ms"]
    res.update(_batched_steps(obs, T, 5 if quick else 20, FAST))

    # training epochs on 10 x 4,000 steps
    xd, _ = generate_pfsm_dataset()
    mask = np.ones(xd.shape[:2], np.float32)
    tr = Trainer(xd, mask, seed=0, chunk_len=100)
    res["train_epoch_default_s"] = _median_time(tr.train_epoch, 3 if quick else 7)
    full = Trainer(xd, mask, seed=0, chunk_len=None)
    res["train_epoch_full_bptt_s"] = _median_time(full.train_epoch, 1 if quick else 3, warmup=0 if quick else 1)
    res["paper_50k_epochs_full_bptt_h"] = res["train_epoch_full_bptt_s"] * 50_000 / 3600
    res["default_5k_epochs_min"] = res["train_epoch_default_s"] * 5000 / 60

    print(f"model: {model_name}; window {T}; one thread; medians")
    print(f"{'ER iteration (fwd+bwd wrt A)':34s} {'ms':>9s} {'x fast':>8s}")
    print(f"{'  eager, step by step':34s} {res['eager_stepwise_ms']:9.3f} {res['ratio_stepwise_over_fast']:8.1f}")
    print(f"{'  eager reference (model.py)':34s} {res['eager_reference_ms']:9.3f} {res['ratio_reference_over_fast']:8.1f}")
    print(f"{'  fast, float64 (numba, incl. Adam)':34s} {res['fast_float64_ms']:9.3f} {res['ratio_float64_over_fast']:8.1f}")
    print(f"{'  fast, float64-fastexp (numba)':34s} {res['fast_float64_fastexp_ms']:9.3f} "
          f"{res['fast_float64_fastexp_ms'] / res['fast_ms']:8.1f}")
    print(f"{'  fast, float32 (numba, incl. Adam)':34s} {res['fast_ms']:9.3f} {1.0:8.1f}  (goal <= 0.21)")
    st = res["storage"]
    print(f"float64 weights stored in {st['chosen']} on this core (the same bits either way): float64 over float32 "
          f"storage {st['probe_float64_over_float32']:.2f} in the probe, {st['iteration_float64_over_float32']:.2f} "
          f"in whole iterations; the chosen storage is {'' if st['chosen_is_faster'] else 'not '}the faster")
    roof = res["roofline"]
    print(f"roofline ({roof['cpu']['model']}, numba target {roof['cpu']['numba_target']}; "
          f"{roof['macs_per_iteration']:,} multiply-adds per iteration): " + ", ".join(
              f"{p} {r['gflops']:.2f} GFLOP/s = {100 * r['fraction_of_peak']:.1f} % of the probed {r['peak_gflops']:.1f} "
              f"({r['probe_width_bits']}-bit vectors), {100 * r['fraction_of_mul_add_roof']:.1f} % of the "
              f"multiply-then-add roof {r['mul_add_roof_gflops']:.1f}"
              for p, r in roof.items() if p in PRECISIONS))
    for prec, p in res["profile"].items():
        print(f"profile, {prec}: recurrence {100 * p['recurrence']:.0f} %, time-parallel blocks "
              f"{100 * p['time_parallel']:.0f} %, Adam {100 * p['adam']:.0f} %")
    print(f"ER step at {settings.iterations} iterations: {res['er_step_ms']:.2f} ms (float64), "
          f"{res['er_step_float32_ms']:.2f} ms (float32)")
    print(f"4 models, one step each (sequential): {res['four_models_step_ms']:.2f} ms "
          f"({res['four_models_steps_per_s']:.1f} steps/s)")
    print(f"batched ER step, {FAST} (B problems, one call): " + ", ".join(
        f"B={b} {ms:.2f} ms ({res['batched_ratio_to_1'][b]:.2f}x B=1, {res['batched_ms_per_problem'][b]:.2f} per problem)"
        for b, ms in res["batched_step_ms"].items()))
    print(f"training epoch, 10 x 4,000: default (TBPTT chunks of 100) {res['train_epoch_default_s']:.3f} s, "
          f"full BPTT {res['train_epoch_full_bptt_s']:.2f} s")
    print(f"  paper budget 50,000 epochs full BPTT: {res['paper_50k_epochs_full_bptt_h']:.1f} h; "
          f"default 5,000 epochs: {res['default_5k_epochs_min']:.1f} min")
    return res
