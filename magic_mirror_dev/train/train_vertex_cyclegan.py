"""The paper's ablation "CycleGAN learned in the original shape spaces" (fig:novae), for the benchmark:
G_v: X -> Y and F_v: Y -> X act on raw vertex coordinates (mm about each domain's mean) with the same
losses as the latent CycleGAN (L_adv with the same PCA-feature mesh discriminators, L_cyc on vertices,
L_ang, L_pair on the outputs), no VAE. Only G_v is exported (float16, vertex_cyclegan.npz).
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn
import torch.nn.functional as Fn

from magic_mirror_addon.head import load_head
from .export import write_npz
from magic_mirror_addon.translate.theta import landmark_matrix, loop_indices
from .train_nets import MeshDiscriminator, csr
from .train_translator import (BATCH, MU_ANG, MU_CYC, MU_PAIR, Batcher, load_data, log, pair_loss, pca, theta_torch)

HIDDEN = 128


class VertexMapper(nn.Module):
    def __init__(self, n: int):
        super().__init__()
        self.l1, self.l2, self.l3 = nn.Linear(n, HIDDEN), nn.Linear(HIDDEN, HIDDEN), nn.Linear(HIDDEN, n)

    def forward(self, u: torch.Tensor) -> torch.Tensor:
        b = len(u)
        return self.l3(Fn.elu(self.l2(Fn.elu(self.l1(u.reshape(b, -1)))))).reshape(u.shape)


def train(data_dir: Path, out: Path, minutes: float, seed: int = 0) -> Path:
    torch.set_num_threads(1)
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    head = load_head()
    data = load_data(Path(data_dir), head, seed)
    x = data["x"]
    yk = "y1" if "y1" in data else "y2"
    y = data[yk]
    mx, Px, sx = pca(x.u[~x.held], 64, rng)
    my, Py, sy = pca(y.u[~y.held], 64, rng)
    xb, yb = Batcher(x, rng, mx), Batcher(y, rng, my)
    n = head.n_vertices * 3
    G, F = VertexMapper(n), VertexMapper(n)
    Dx, Dy = MeshDiscriminator(Px, sx), MeshDiscriminator(Py, sy)
    og = torch.optim.Adam(list(G.parameters()) + list(F.parameters()), 2e-4, betas=(0.5, 0.999))
    od = torch.optim.Adam(list(Dx.parameters()) + list(Dy.parameters()), 2e-4, betas=(0.5, 0.999))
    L = csr(landmark_matrix(head))
    tp, tc, tn = [torch.from_numpy(a) for a in loop_indices()]
    tmpl = torch.from_numpy(head.vertices.reshape(1, -1, 3) * 1000.0)
    mxt, myt = torch.from_numpy(mx).reshape(1, -1, 3), torch.from_numpy(my).reshape(1, -1, 3)
    # the two domains' means differ: G_v maps X-mean-relative input to Y-mean-relative output
    t0, step, hist = time.time(), 0, []
    while time.time() - t0 < minutes * 60:
        xi = xb.labelled(4, BATCH // 4) if len(xb.id_keys) else xb.random(BATCH)
        ux, uy = xb.tensor(xi), yb.tensor(yb.random(BATCH))
        gy, fx = G(ux), F(uy)
        th_x = theta_torch(ux + mxt + tmpl, L, tp, tc, tn)
        th_y = theta_torch(uy + myt + tmpl, L, tp, tc, tn)
        adv = torch.mean((Dy(Dy.features(gy)) - 1) ** 2) + torch.mean((Dx(Dx.features(fx)) - 1) ** 2)
        cyc = torch.mean(torch.abs(F(gy) - ux)) + torch.mean(torch.abs(G(fx) - uy))
        ang = torch.mean(torch.sum((theta_torch(gy + myt + tmpl, L, tp, tc, tn) - th_x) ** 2, 1)) + \
            torch.mean(torch.sum((theta_torch(fx + mxt + tmpl, L, tp, tc, tn) - th_y) ** 2, 1))
        pair = pair_loss(gy.reshape(BATCH, -1), torch.from_numpy(x.ids[xi])) if len(xb.id_keys) else torch.zeros(())
        loss = adv + MU_CYC * cyc + MU_ANG * ang + MU_PAIR * pair
        og.zero_grad()
        loss.backward()
        og.step()
        ry, rx = Dy.features(yb.tensor(yb.random(BATCH))), Dx.features(xb.tensor(xb.random(BATCH)))
        dl = 0.5 * (torch.mean((Dy(ry) - 1) ** 2) + torch.mean(Dy(Dy.features(gy.detach())) ** 2)
                    + torch.mean((Dx(rx) - 1) ** 2) + torch.mean(Dx(Dx.features(fx.detach())) ** 2))
        od.zero_grad()
        dl.backward()
        od.step()
        step += 1
        if step % 25 == 0:
            hist.append([step, time.time() - t0, loss.item(), adv.item(), cyc.item(), ang.item(), pair.item(), dl.item()])
        if step % 200 == 0:
            log(f"vertex cyclegan step {step} loss={loss.item():.4g} cyc={cyc.item():.4g} ang={ang.item():.4g}")
    sd = {k: v.detach().numpy().astype(np.float16) for k, v in G.state_dict().items()}
    arrays = {f"g__{k}": v for k, v in sd.items()}
    arrays["x_mean_mm"] = (head.vertices.reshape(-1) * 1000.0 + mx).astype(np.float32)
    arrays["y_mean_mm"] = (head.vertices.reshape(-1) * 1000.0 + my).astype(np.float32)
    arrays["meta"] = np.array(json.dumps({"format": "magic-mirror-vertex-cyclegan/1", "hidden": HIDDEN, "steps": step,
                                          "minutes": round((time.time() - t0) / 60, 2), "data": str(data_dir),
                                          "history_keys": ["step", "s", "loss", "adv", "cyc", "ang", "pair", "disc"],
                                          "history": hist[-40:]}))
    out = Path(out)
    write_npz(out, arrays)
    log(f"vertex cyclegan: {step} steps, wrote {out}")
    return out


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description="train the raw-vertex-space CycleGAN comparison")
    ap.add_argument("--data", required=True)
    ap.add_argument("-o", "--out", required=True)
    ap.add_argument("--minutes", type=float, default=8.0)
    a = ap.parse_args()
    train(Path(a.data), Path(a.out), a.minutes)
