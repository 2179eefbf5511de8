"""PV-RNN reference model: KL, equation consistency, checkpoints and their errors."""

import json

import numpy as np
import pytest
import torch

from torobo_sim.cli import main
from torobo_sim.errors import OutputExists, UserError
from torobo_sim.pvrnn import model as M
from torobo_sim.pvrnn.checkpoint import load_model, save_checkpoint

torch.set_num_threads(1)


def test_kl_matches_torch_distributions():
    g = torch.Generator().manual_seed(0)
    mq, mp = torch.randn(50, 4, generator=g), torch.randn(50, 4, generator=g)
    sq, sp = torch.rand(50, 4, generator=g) + 0.05, torch.rand(50, 4, generator=g) + 0.05
    ours = M.kl_diag_gaussians(mq, sq, mp, sp)
    ref = torch.distributions.kl_divergence(torch.distributions.Normal(mq, sq), torch.distributions.Normal(mp, sp)).sum(-1)
    torch.testing.assert_close(ours, ref, rtol=1e-5, atol=1e-6)
    assert ours.shape == (50,)


def test_forward_matches_stepwise_equations():
    """The vectorised/fused forward equals a step-by-step pass through the named functions."""
    m = M.init_weights(M.PVRNN(), 1).double()
    g = torch.Generator().manual_seed(2)
    T = 12
    a_mu = [torch.randn(3, T, z, generator=g, dtype=torch.float64) for z in (2, 4)]
    a_sg = [0.3 * torch.randn(3, T, z, generator=g, dtype=torch.float64) for z in (2, 4)]
    eps = [torch.randn(3, T, z, generator=g, dtype=torch.float64) for z in (2, 4)]
    out = m(a_mu, a_sg, eps, t0=True)
    st = m.zero_state(3, torch.float64)
    for t in range(T):
        pri = m.priors(st, torch.full((3,), t == 0))
        z, kl = [], []
        for l in range(2):
            mq, sq = M.posterior(a_mu[l][:, t], a_sg[l][:, t])
            z.append(M.sample_z(mq, sq, eps[l][:, t]))
            kl.append(M.kl_diag_gaussians(mq, sq, *pri[l]))
        st = m.step(st, z)
        torch.testing.assert_close(out["x_bar"][:, t], M.output(st.d[0], m.w_out))
        torch.testing.assert_close(out["kl"][:, t], torch.stack(kl, -1))
    torch.testing.assert_close(out["d2"][:, -1], st.d[1])


def test_free_energy_normalisation():
    recon = torch.tensor([[1.0, 2.0]])
    kl = torch.tensor([[[1.0, 10.0], [2.0, 20.0]]])
    assert float(M.free_energy(recon, kl, (0.5, 0.1))) == pytest.approx(3 + 0.5 * 3 + 0.1 * 30)


def _save(tmp_path, model, name="m.pt"):
    p = tmp_path / name
    save_checkpoint(p, model, {"data": "pfsm", "seed": 0})
    return p


def test_checkpoint_roundtrip(tmp_path):
    m = M.init_weights(M.PVRNN(), 0)
    p = _save(tmp_path, m)
    m2, meta = load_model(p)
    assert meta["data"] == "pfsm"
    for (k, v), v2 in zip(m.state_dict().items(), m2.state_dict().values()):
        torch.testing.assert_close(v, v2)
    assert p.stat().st_size < 100_000


def test_checkpoint_errors_are_one_line(tmp_path):
    with pytest.raises(UserError, match="not found"):
        load_model(tmp_path / "missing.pt")
    junk = tmp_path / "junk.pt"
    junk.write_text("hello")
    with pytest.raises(UserError, match="not a PV-RNN checkpoint"):
        load_model(junk)
    wrong = M.PVRNN(M.PVRNNConfig(d_sizes=(50, 30)))
    p = _save(tmp_path, wrong, "wrong.pt")
    ck = torch.load(p, weights_only=True)
    ck["config"] = M.PVRNNConfig().to_dict()  # claims the standard shapes
    torch.save(ck, p)
    with pytest.raises(UserError, match="wrong shape") as e:
        load_model(p)
    assert "\n" not in str(e.value) and "wrong.pt" in str(e.value)
    m = M.init_weights(M.PVRNN(), 0)
    with torch.no_grad():
        m.w_out.weight[0, 0] = float("nan")
    p = _save(tmp_path, m, "nan.pt")
    with pytest.raises(UserError, match="NaN"):
        load_model(p)


def test_cli_bad_checkpoint_exit_2(tmp_path, capsys):
    m = M.init_weights(M.PVRNN(), 0)
    with torch.no_grad():
        m.w_dd[0].bias[3] = float("nan")
    p = _save(tmp_path, m, "nan.pt")
    rc = main(["train", "--data", "pfsm", "--seed", "0", "--init", str(p), "--out", str(tmp_path / "o.pt"), "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "nan.pt" in err and "Traceback" not in err
    rc = main(["train", "--data", "pfsm", "--seed", "0", "--init", str(tmp_path / "nope.pt"), "--out", str(tmp_path / "o.pt")])
    assert rc == 2 and "not found" in capsys.readouterr().err
    assert not (tmp_path / "o.pt").exists()


def test_cli_refuses_overwrite_and_missing_task3(tmp_path, capsys):
    out = tmp_path / "x.pt"
    out.write_bytes(b"keep")
    assert main(["train", "--data", "pfsm", "--seed", "0", "--out", str(out)]) == 2
    assert "--force" in capsys.readouterr().err and out.read_bytes() == b"keep"
    from torobo_sim.pvrnn.train import load_data

    with pytest.raises(UserError, match="no Task 3 recordings"):
        load_data("task3", tmp_path)


def test_task3_loader_pads_and_masks(tmp_path):
    from torobo_sim.pvrnn.train import Trainer, load_data

    for i, T in enumerate((30, 45)):
        np.savez(tmp_path / f"kinesthetic_seed{i}.npz", x=np.zeros((T, 4), np.float32) + 0.1 * i)
    x, mask, info = load_data("task3", tmp_path)
    assert x.shape == (2, 45, 4) and mask.sum() == 75 and info["lengths"] == [30, 45]
    tr = Trainer(x, mask, seed=0, chunk_len=20)
    log = tr.train_epoch()
    assert np.isfinite(log.loss) and tr.x.shape == (6, 20, 4)


def test_training_lowers_loss_and_resumes(tmp_path):
    from torobo_sim.pvrnn.train import Trainer

    x = np.stack([np.tile(np.sin(np.linspace(0, 2 * np.pi, 20, endpoint=False))[:, None] * [0.5, 0.3, -0.5, 0.2], (3, 1))])
    x = x.astype(np.float32)
    mask = np.ones(x.shape[:2], np.float32)
    tr = Trainer(x, mask, seed=0, chunk_len=20)
    first = tr.train_epoch().loss
    for _ in range(30):
        last = tr.train_epoch().loss
    assert last < first
    tr2 = Trainer(x, mask, seed=0, chunk_len=20)
    tr2.load_state_dict(tr.state_dict())
    assert tr2.train_epoch().loss == pytest.approx(tr.train_epoch().loss, rel=1e-5)


def test_train_command_resumes_and_writes_card(tmp_path):
    import os

    from torobo_sim.pvrnn.train import train, train_state_path

    out = tmp_path / f"pytest_resume_{os.getpid()}.pt"
    state = train_state_path(out)
    try:
        c1 = train("pfsm", 5, out, epochs=2, progress=False)
        assert c1["epochs"] == 2 and state.is_file() and out.is_file()
        with pytest.raises(OutputExists, match="exists"):
            train("pfsm", 5, out, epochs=3, resume=True, progress=False)
        c2 = train("pfsm", 5, out, epochs=3, resume=True, force=True, progress=False)
        card = json.loads(out.with_suffix(".json").read_text())
        assert c2["epochs"] == 3 == card["epochs"] and card["seed"] == 5 and card["data"] == "pfsm"
        assert set(card["final_loss_terms"]) == {"loss", "recon", "kl1", "kl2"} and "quality" in card
        _, meta = load_model(out)
        assert meta["data_hash"] == card["data_hash"] and meta["epochs"] == 3
    finally:
        state.unlink(missing_ok=True)


@pytest.mark.parametrize("dtype,tol", [(torch.float64, 1e-12), (torch.float32, 1e-5)])
def test_numba_recurrence_matches_the_torch_loop(dtype, tol):
    """fast_bptt.fused_recurrence against _fused_updates' torch loop: the states and the
    gradients of a loss on every step's d and the final state, w.r.t. the weights, z and the
    state before."""
    from torobo_sim.pvrnn.fast_bptt import fused_recurrence

    m = M.init_weights(M.PVRNN(), 3).to(dtype)
    g = torch.Generator().manual_seed(0)
    B, T = 3, 40
    z = [torch.randn(B, T, 2, generator=g, dtype=dtype, requires_grad=True),
         torch.randn(B, T, 4, generator=g, dtype=dtype, requires_grad=True)]
    st = M.State([torch.randn(B, 60, generator=g, dtype=dtype, requires_grad=True), torch.randn(B, 30, generator=g, dtype=dtype, requires_grad=True)],
                 [torch.tanh(torch.randn(B, 60, generator=g, dtype=dtype)).requires_grad_(), torch.tanh(torch.randn(B, 30, generator=g, dtype=dtype)).requires_grad_()])
    out = {}
    for name, rec in (("torch", None), ("numba", fused_recurrence)):
        m.zero_grad()
        for v in z + st.h + st.d:
            v.grad = None
        (d1, d2), fin = m._fused_updates(st, z, rec)
        ((d1 ** 2).sum() + (0.3 * d2).sum() + (fin.h[0] ** 2).sum() + fin.d[1].sum()).backward()
        out[name] = [d1.detach(), d2.detach(), fin.h[1].detach()] + [p.grad.clone() for p in m.parameters() if p.grad is not None] \
            + [v.grad.clone() for v in z + st.h + st.d]
    assert len(out["torch"]) == len(out["numba"]) > 10
    for a, b in zip(out["numba"], out["torch"]):
        assert float((a - b).abs().max()) <= tol * float(b.abs().max())


def test_full_bptt_trains_through_the_numba_recurrence():
    from torobo_sim.pvrnn.fast_bptt import fused_recurrence
    from torobo_sim.pvrnn.train import Trainer

    x = np.stack([np.tile(np.sin(np.linspace(0, 2 * np.pi, 20, endpoint=False))[:, None] * [0.5, 0.3, -0.5, 0.2], (3, 1))])
    x = x.astype(np.float32)
    mask = np.ones(x.shape[:2], np.float32)
    fast, ref = Trainer(x, mask, seed=0, chunk_len=None), Trainer(x, mask, seed=0, chunk_len=None)
    assert fast.recurrence is fused_recurrence and Trainer(x, mask, seed=0, chunk_len=20).recurrence is None
    ref.recurrence = None
    losses = [(fast.train_epoch().loss, ref.train_epoch().loss) for _ in range(20)]
    assert losses[-1][0] < losses[0][0]
    for a, b in losses:
        assert a == pytest.approx(b, rel=1e-4)
