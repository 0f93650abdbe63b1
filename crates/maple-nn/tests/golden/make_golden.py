"""Golden values for maple-nn from PyTorch (float64), kept beside the JSON they produce.

Run from the repository root with the benchmark venv (bench/setup_venv.sh):
    bench/.venv/bin/python crates/maple-nn/tests/golden/make_golden.py
The Rust test `tests/golden.rs` reads `golden.json`; Python is not needed to run it.
"""
import json
import math
import pathlib

import torch

torch.manual_seed(0)
torch.set_default_dtype(torch.float64)
out = {"torch_version": torch.__version__}

# GRU: batch 2, T 3, in 4, hidden 5, from a given h0; loss = Σ wy·y + Σ wh·h_T.
B, T, I, H = 2, 3, 4, 5
gru = torch.nn.GRU(I, H, batch_first=True)
x = torch.randn(B, T, I, requires_grad=True)
h0 = (0.5 * torch.randn(1, B, H)).requires_grad_(True)
wy = torch.randn(B, T, H)
wh = torch.randn(B, H)
y, hT = gru(x, h0)
loss = (wy * y).sum() + (wh * hT[0]).sum()
loss.backward()
out["gru"] = {
    "B": B, "T": T, "I": I, "H": H,
    "weight_ih": gru.weight_ih_l0.detach().flatten().tolist(),
    "weight_hh": gru.weight_hh_l0.detach().flatten().tolist(),
    "bias_ih": gru.bias_ih_l0.detach().flatten().tolist(),
    "bias_hh": gru.bias_hh_l0.detach().flatten().tolist(),
    "x": x.detach().flatten().tolist(),
    "h0": h0.detach().flatten().tolist(),
    "wy": wy.flatten().tolist(),
    "wh": wh.flatten().tolist(),
    "y": y.detach().flatten().tolist(),
    "loss": loss.item(),
    "grad_weight_ih": gru.weight_ih_l0.grad.flatten().tolist(),
    "grad_weight_hh": gru.weight_hh_l0.grad.flatten().tolist(),
    "grad_bias_ih": gru.bias_ih_l0.grad.flatten().tolist(),
    "grad_bias_hh": gru.bias_hh_l0.grad.flatten().tolist(),
    "grad_x": x.grad.flatten().tolist(),
    "grad_h0": h0.grad.flatten().tolist(),
}

# Adam: 5 steps on a fixed quadratic, lr 0.01, betas (0.9, 0.999), eps 1e-8, then AdamW wd 0.1.
def adam_run(cls, **kw):
    p = torch.tensor([1.0, -2.0, 0.5, 3.0], requires_grad=True)
    opt = cls([p], lr=0.01, betas=(0.9, 0.999), eps=1e-8, **kw)
    target = torch.tensor([0.0, 1.0, -1.0, 2.0])
    for _ in range(5):
        opt.zero_grad()
        ((p - target) ** 2 * torch.tensor([1.0, 0.5, 2.0, 0.1])).sum().backward()
        opt.step()
    return p.detach().tolist()

out["adam"] = adam_run(torch.optim.Adam)
out["adam_l2"] = adam_run(torch.optim.Adam, weight_decay=0.1)
out["adamw"] = adam_run(torch.optim.AdamW, weight_decay=0.1)

# Tanh-Gaussian: log-prob of a reparameterised sample, SAC style.
mu = torch.tensor([[0.3, -1.2], [2.0, 0.1]])
log_std = torch.tensor([[-0.5, 0.2], [-1.0, 1.5]])
eps = torch.tensor([[0.7, -1.5], [0.3, -0.2]])
u = mu + log_std.exp() * eps
normal = torch.distributions.Normal(mu, log_std.exp())
logp = normal.log_prob(u).sum(-1) - (2 * (math.log(2) - u - torch.nn.functional.softplus(-2 * u))).sum(-1)
out["tanh_gaussian"] = {"mu": mu.flatten().tolist(), "log_std": log_std.flatten().tolist(),
                        "eps": eps.flatten().tolist(), "action": torch.tanh(u).flatten().tolist(),
                        "logp": logp.tolist()}

path = pathlib.Path(__file__).with_name("golden.json")
path.write_text(json.dumps(out, indent=1))
print("wrote", path)
