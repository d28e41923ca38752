"""Training of the VAE-CycleGAN translator (torch, imported lazily by ``train-translator``).

Phases (each gets a share of the time budget, each checkpoints and resumes):
  1. VAE_X on the regular shapes X (L_VAE* = L_rec + mu_KL L_KL + mu_exp L_exp + mu_id L_id);
  2. VAE_Y on the caricatures Y1 (L_VAE) and Y2 (L_VAE + mu_id L_id), its convolutions started from VAE_X's;
  3. latent codes of every shape precomputed with the frozen encoders;
  4. the latent CycleGAN G: X->Y, F: Y->X with mesh discriminators on decoded shapes (L_adv),
     mu_cyc L_cyc, mu_ang L_ang (Theta), mu_pair L_pair (cosine contrastive with margin tau);
  5. export (translator.npz: plain arrays), a report (report.json, loss curves PNG).
The constants and their rescaling to our units are in docs/translator.md.
"""

from __future__ import annotations

import json
import zipfile
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as Fn

from magic_mirror_addon.head import load_head
from magic_mirror_addon.translate.errors import TranslatorDataError
from magic_mirror_addon.translate.hierarchy import build_hierarchy
from magic_mirror_addon.translate.theta import landmark_matrix, loop_indices
from .train_nets import (IdentityHead, Mapper, MeshDiscriminator, MeshVAE, csr, init_mapper_as_identity)

# loss weights (paper, Implementation Details) for shapes in millimetres, see docs/translator.md
MU_KL = 1e-5
MU_EXP = 5.0
MU_ID = 1.0
MU_CENTRE = 0.01  # mu_c of the centre loss (not given by the paper)
MU_CYC = 10.0
MU_ANG = 5.0
MU_PAIR = 1.0
# not in the paper: one person's caricatures differ from each other as that person's regular shapes do
# (L_dexp below, mean |.| per coordinate in mm); the paper's L_pair alone left the identity drifting with
# the expression (bench translate: identity_ratio 0.205 vs the 3D-Baseline's 0.104) and the skull moving
# with the jaw
MU_DEXP = 2.0
MU_ADV = 3.0  # the paper: 1; ours 3 (docs/translator.md)
TAU = 0.5  # contrastive margin on the cosine distance (not given by the paper)
LATENT_X, LATENT_Y = 200, 350
GRAD_CLIP = 100.0  # gradient norm clip of every optimizer step (VAE_X norms run 50-80: only spikes are cut)
LOGVAR_LIMIT = 10.0
PCA_K = 128
ID_CAPACITY_Y = 2048  # classes of the Y identity head (Y2 may be read after VAE_Y has started)
BATCH = 16
LR_VAE, LR_GAN = 1e-3, 2e-4
PHASE_SHARE = {"vae_x": 0.32, "vae_y": 0.38, "gan": 0.24}  # the rest: latents, export, report


@dataclass
class Domain:
    name: str
    u: np.ndarray  # (N, V, 3) float16 mm about the template
    ids: np.ndarray  # (N,) int, -1 = unlabelled
    held: np.ndarray  # (N,) bool held out of training


@dataclass
class Progress:
    phase: str = "vae_x"
    step: int = 0
    elapsed: dict = field(default_factory=dict)
    history: dict = field(default_factory=dict)


def log(msg: str) -> None:
    print(time.strftime("%H:%M:%S"), msg, flush=True)


# ---------------------------------------------------------------- data

def held_out_mask(ids: np.ndarray, frac: float, rng: np.random.Generator) -> np.ndarray:
    """Hold out whole identities (labelled) or single shapes (unlabelled)."""
    held = np.zeros(len(ids), bool)
    lab = ids >= 0
    if lab.any():
        u = np.unique(ids[lab])
        pick = rng.choice(u, max(1, int(round(frac * len(u)))), replace=False)
        held |= np.isin(ids, pick) & lab
    n = int((~lab).sum())
    if n:
        idx = np.nonzero(~lab)[0]
        held[rng.choice(idx, max(1, int(round(frac * n))), replace=False)] = True
    return held


def load_data(data_dir: Path, head, seed: int = 0, names=("x", "y1", "y2")) -> dict[str, Domain]:
    """The domains of a data folder (data_format.py). Y1 shapes are unlabelled (L_VAE only). Shapes of
    ``x_heldout`` / ``y1_heldout`` join their domain as held out; without them 5 % are held out."""
    from magic_mirror_addon.translate.data_format import find_domain_files, read_domain

    files = find_domain_files(data_dir, need_y="y1" in names or "y2" in names)
    rng = np.random.default_rng(seed + len(names))
    out = {}
    for name in names:
        if name not in files:
            continue
        t = time.time()
        for attempt in range(4):  # a file being rewritten by the data synthesis: try again
            try:
                u, ids = read_domain(files[name], head.vertices, labelled=name != "y1")
                break
            except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
                if attempt == 3:
                    raise TranslatorDataError(f"{files[name]} cannot be read ({exc}): rewrite it") from exc
                log(f"{files[name]} unreadable ({exc}); trying again in 20 s")
                time.sleep(20)
        extra = files.get(name + "_heldout")
        if extra is not None:
            hu, hids = read_domain(extra, head.vertices, labelled=name != "y1")
            hids = np.where(hids >= 0, hids + (ids.max() + 1 if len(ids) else 0), -1)
            held = np.concatenate([np.zeros(len(u), bool), np.ones(len(hu), bool)])
            u, ids = np.concatenate([u, hu]), np.concatenate([ids, hids])
        else:
            held = held_out_mask(ids, 0.05, rng)
        out[name] = Domain(name, u, ids, held)
        log(f"data {name}: {len(u)} shapes ({held.sum()} held out) from {files[name]}, "
            f"{len(np.unique(ids[ids >= 0]))} identities, {time.time() - t:.0f} s")
    return out


def quick_data(head, out_dir: Path, n_ids: int = 30, n_exp: int = 12, n_y1: int = 300, seed: int = 0) -> Path:
    """A small synthetic data set from the identity space (for smoke runs and tests)."""
    rng = np.random.default_rng(seed)

    def expr() -> np.ndarray:
        w = np.zeros(46, np.float32)
        k = rng.integers(1, 4)
        w[rng.choice(46, k, replace=False)] = rng.uniform(0.2, 1.0, k)
        return w

    def shapes(ids_coef, n_e):
        v, lab = [], []
        for i, c in enumerate(ids_coef):
            for j in range(n_e):
                v.append(head.shape(c, expr() if j else None)), lab.append(i)
        return np.stack(v).astype(np.float32), np.array(lab)

    out_dir.mkdir(parents=True, exist_ok=True)
    xc = [head.sample_identity(rng) for _ in range(n_ids)]
    v, lab = shapes(xc, n_exp)
    np.savez(out_dir / "x.npz", vertices=v, identity=lab)
    yc = [head.sample_identity(rng) * rng.uniform(1.8, 2.6) for _ in range(n_y1)]
    v1 = np.stack([head.shape(c, expr() if rng.random() < 0.3 else None) for c in yc]).astype(np.float32)
    np.savez(out_dir / "y1.npz", vertices=v1)
    v2, lab2 = shapes([head.sample_identity(rng) * rng.uniform(1.8, 2.6) for _ in range(n_ids)], n_exp)
    np.savez(out_dir / "y2.npz", vertices=v2, identity=lab2)
    return out_dir


def randomized_pca(a: np.ndarray, k: int, rng: np.random.Generator, oversample: int = 24, iters: int = 2):
    """Top-k principal directions of the rows of ``a`` (centred by the caller): randomized range
    finder with power iterations (Halko et al. 2011); an exact SVD of 6000 x 9780 takes minutes here."""
    k = min(k, *a.shape)
    l = min(k + oversample, *a.shape)
    q, _ = np.linalg.qr(a @ rng.standard_normal((a.shape[1], l)).astype(a.dtype))
    for _ in range(iters):
        q, _ = np.linalg.qr(a.T @ q)
        q, _ = np.linalg.qr(a @ q)
    _, s, vt = np.linalg.svd(q.T @ a, full_matrices=False)
    return s[:k], vt[:k]


def pca(u: np.ndarray, k: int, rng: np.random.Generator, max_rows: int = 6000):
    """Mean (V*3,) and k orthonormal components with their std, of (N, V, 3) mm shapes."""
    idx = rng.choice(len(u), min(len(u), max_rows), replace=False)
    a = u[idx].reshape(len(idx), -1).astype(np.float32)
    mean = a.mean(0, dtype=np.float64).astype(np.float32)
    s, vt = randomized_pca(a - mean, k, rng)
    std = s / math.sqrt(max(len(a) - 1, 1))
    std = np.maximum(std, max(1e-2, 1e-3 * std[0]))  # near-null directions: no huge latent values
    return mean, vt.astype(np.float32), std.astype(np.float32)


class Batcher:
    """Batches of P identities x K shapes each (labelled) or random shapes (unlabelled)."""

    def __init__(self, dom: Domain, rng: np.random.Generator, mean: np.ndarray):
        self.dom, self.rng, self.mean = dom, rng, mean.reshape(1, -1, 3)
        train = ~dom.held
        self.idx = np.nonzero(train)[0]
        self.by_id: dict[int, np.ndarray] = {}
        lab = train & (dom.ids >= 0)
        if lab.any():
            order = np.argsort(dom.ids[lab], kind="stable")
            li = np.nonzero(lab)[0][order]
            u, start = np.unique(dom.ids[li], return_index=True)
            for i, s, e in zip(u, start, list(start[1:]) + [len(li)]):
                self.by_id[int(i)] = li[s:e]
        self.id_keys = np.array(sorted(self.by_id))
        self.unlabelled = np.nonzero(train & (dom.ids < 0))[0]

    def labelled(self, p: int, k: int) -> np.ndarray:
        ids = self.rng.choice(self.id_keys, p, replace=len(self.id_keys) < p)
        return np.concatenate([self.rng.choice(self.by_id[int(i)], k, replace=len(self.by_id[int(i)]) < k) for i in ids])

    def random(self, n: int) -> np.ndarray:
        pool = self.unlabelled if len(self.unlabelled) else self.idx
        return self.rng.choice(pool, n)

    def tensor(self, idx: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(self.dom.u[idx].astype(np.float32) - self.mean)


# ---------------------------------------------------------------- losses

def guarded_step(opt: torch.optim.Optimizer) -> float:
    """``opt.step()`` with the gradient norm clipped to GRAD_CLIP, skipped (gradients dropped) when
    the gradients are not finite: one bad batch must not turn the whole run into NaN (a 72-minute
    run from the same seed as the bundled model's went NaN at VAE_X step 2,600 without this)."""
    params = [p for g in opt.param_groups for p in g["params"] if p.grad is not None]
    norm = torch.nn.utils.clip_grad_norm_(params, GRAD_CLIP)
    if not torch.isfinite(norm):
        opt.zero_grad()
        return float("nan")  # logged as gnorm=nan: the step was skipped
    opt.step()
    return float(norm)


def kl_loss(mu, lv):  # eq L_KL
    return 0.5 * torch.mean(torch.sum(mu ** 2 + lv.exp() - 1.0 - lv, 1))


def id_loss(head: IdentityHead, mu, labels):  # eq L_id: softmax + centre loss
    f = head(mu)
    ce = Fn.cross_entropy(head.cls(f), labels)
    centre = 0.5 * MU_CENTRE * torch.mean(torch.sum((f - head.centres[labels]) ** 2, 1))
    return ce + centre


def theta_torch(u_abs: torch.Tensor, L: torch.Tensor, p, c, n) -> torch.Tensor:
    """(B, V, 3) mm -> (B, 52) Theta angles (theta.py)."""
    b, v, _ = u_abs.shape
    lm = (L @ u_abs.permute(1, 0, 2).reshape(v, b * 3)).reshape(-1, b, 3).permute(1, 0, 2)
    a = lm[:, p] - lm[:, c]
    q = lm[:, n] - lm[:, c]
    return torch.atan2(torch.linalg.norm(torch.cross(a, q, dim=-1), dim=-1) + 1e-12, (a * q).sum(-1))


def pair_loss(z: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:  # eq L_pair
    zn = Fn.normalize(z, dim=1)
    d = 1.0 - zn @ zn.T
    same = (labels[:, None] == labels[None, :]).float()
    iu = torch.triu_indices(len(z), len(z), 1)
    d, same = d[iu[0], iu[1]], same[iu[0], iu[1]]
    return torch.mean(same * d + (1 - same) * torch.clamp(TAU - d, min=0.0))


def expression_difference_loss(out: torch.Tensor, inp: torch.Tensor, group: int) -> torch.Tensor:
    """L_dexp: shapes come in consecutive groups of ``group`` of one identity; within a group the
    translated shapes (B, V, 3) must differ from the group's mean as the inputs do (mm, mean |.|), so
    expressions carry over and the identity stays one per person."""
    b = len(out) // group * group
    o = out[:b].reshape(-1, group, *out.shape[1:])
    i = inp[:b].reshape(-1, group, *inp.shape[1:])
    return torch.mean(torch.abs((o - o.mean(1, keepdim=True)) - (i - i.mean(1, keepdim=True))))


# ---------------------------------------------------------------- trainer

class Trainer:
    """The whole run. X is needed at the start; Y1 / Y2 are read when VAE_Y begins (``ensure_y``), so a
    data set still being written can be used: until Y is complete VAE_X keeps training."""

    def __init__(self, data: dict[str, Domain], out: Path, minutes: float, seed: int = 0, init: Path | None = None,
                 data_dir: Path | None = None, wait_y: bool = True):
        self.data, self.out, self.budget = data, out, minutes * 60.0
        self.data_dir, self.wait_y, self.seed = data_dir, wait_y, seed
        self.head = load_head()
        self.rng = np.random.default_rng(seed)
        torch.manual_seed(seed)
        self.hier = build_hierarchy(self.head.vertices, self.head.triangles)
        L = landmark_matrix(self.head)
        self.L = csr(L)
        self.Lnp = L
        self.tp, self.tc, self.tn = [torch.from_numpy(a) for a in loop_indices()]
        self.template_mm = self.head.vertices.reshape(1, -1, 3).astype(np.float32) * 1000.0
        x = data["x"]
        self.mx, self.Px, self.sx = pca(x.u[~x.held], PCA_K, self.rng)
        n_idx = int(x.ids.max()) + 1 if (x.ids >= 0).any() else 1
        self.vae_x = MeshVAE(self.hier, LATENT_X, self.Px, self.sx)
        self.id_x = IdentityHead(LATENT_X, n_idx)
        self.opt = {"vae_x": torch.optim.Adam(list(self.vae_x.parameters()) + list(self.id_x.parameters()), LR_VAE)}
        self.y_ready = False
        self.prog = Progress()
        self.init = init
        self.ckpt = out / "checkpoint.pt"
        self.t_start = time.time()

    def y_available(self) -> bool:
        """A caricature domain can be read (Y1 or Y2; the other joins VAE_Y when it is written)."""
        if any(k in self.data for k in ("y1", "y2")):
            return True
        from magic_mirror_addon.translate.data_format import complete_domains

        return self.data_dir is not None and bool({"y1", "y2"} & complete_domains(self.data_dir))

    def load_new_y(self) -> bool:
        """Read a caricature domain that has been written since (during VAE_Y); True if one was."""
        if self.data_dir is None or self.prog.phase != "vae_y":
            return False
        from magic_mirror_addon.translate.data_format import complete_domains

        new = [k for k in ("y1", "y2") if k not in self.data and k in complete_domains(self.data_dir)]
        if new:
            self.data.update(load_data(self.data_dir, self.head, self.seed, names=tuple(new)))
        return bool(new)

    def ensure_y(self, pca_y=None) -> None:
        """Read the written caricature domains (if not given) and build VAE_Y, G, F, discriminators."""
        if self.y_ready:
            return
        if not any(k in self.data for k in ("y1", "y2")):
            from magic_mirror_addon.translate.data_format import complete_domains

            names = tuple(k for k in ("y1", "y2") if k in complete_domains(self.data_dir))
            self.data.update(load_data(self.data_dir, self.head, self.seed, names=names))
        ys = [self.data[k] for k in ("y1", "y2") if k in self.data]
        if pca_y is None:
            yu = np.concatenate([d.u[self.rng.choice(np.nonzero(~d.held)[0], min(3000, int((~d.held).sum())), replace=False)]
                                 for d in ys]).astype(np.float32)
            if "y2" not in self.data:
                # no expressive caricatures yet: the PCA also sees Y1 shapes plus sparse expression mixes
                w = np.zeros((len(yu), 46), np.float32)
                for row in w:
                    k = self.rng.choice(46, 3, replace=False)
                    row[k] = self.rng.uniform(0.2, 1.0, 3)
                expr = np.tensordot(w, self.head.expression_deltas, 1) * 1000.0
                yu = np.concatenate([yu, yu + expr, yu - expr])  # +-: the mean stays Y's own
            pca_y = pca(yu, PCA_K, self.rng)
        self.my, self.Py, self.sy = pca_y
        y2 = self.data.get("y2")
        n_idy = int(y2.ids.max()) + 1 if y2 is not None and (y2.ids >= 0).any() else 1
        self.vae_y = MeshVAE(self.hier, LATENT_Y, self.Py, self.sy)
        self.id_y = IdentityHead(LATENT_Y, max(n_idy, ID_CAPACITY_Y))
        self.G, self.F = Mapper(LATENT_X, LATENT_Y), Mapper(LATENT_Y, LATENT_X)
        init_mapper_as_identity(self.G, self.Px, self.sx, self.mx, self.Py, self.sy, self.my, LATENT_X, LATENT_Y)
        init_mapper_as_identity(self.F, self.Py, self.sy, self.my, self.Px, self.sx, self.mx, LATENT_Y, LATENT_X)
        self.opt.update({
            "vae_y": torch.optim.Adam(list(self.vae_y.parameters()) + list(self.id_y.parameters()), LR_VAE),
            "gan": torch.optim.Adam(list(self.G.parameters()) + list(self.F.parameters()), LR_GAN, betas=(0.5, 0.999)),
        })
        self.new_discriminators()
        self.y_ready = True

    # -- persistence
    def modules(self):
        m = {"vae_x": self.vae_x, "id_x": self.id_x}
        if self.y_ready:
            m.update({"vae_y": self.vae_y, "id_y": self.id_y, "G": self.G, "F": self.F, "D_x": self.D_x, "D_y": self.D_y})
        return m

    def save(self) -> None:
        state = {k: m.state_dict() for k, m in self.modules().items()}
        state["opt"] = {k: o.state_dict() for k, o in self.opt.items()}
        state["prog"] = asdict(self.prog)
        state["pca"] = [self.mx, self.Px, self.sx] + ([self.my, self.Py, self.sy] if self.y_ready else [])
        tmp = self.ckpt.with_suffix(".tmp")
        torch.save(state, tmp)
        os.replace(tmp, self.ckpt)

    def load(self, path: Path, modules_only: bool = False) -> None:
        state = torch.load(path, weights_only=False)
        self.mx, self.Px, self.sx = state["pca"][:3]
        if len(state["pca"]) > 3 and not modules_only:
            self.ensure_y(tuple(state["pca"][3:]))
        for k, m in self.modules().items():
            if k not in state:
                continue
            own = m.state_dict()
            ok = {n: t for n, t in state[k].items() if n in own and own[n].shape == t.shape}
            m.load_state_dict(ok, strict=False)
        if not modules_only:
            for k, o in self.opt.items():
                if k in state["opt"]:
                    o.load_state_dict(state["opt"][k])
            self.prog = Progress(**state["prog"])

    def new_discriminators(self) -> None:
        """D_X and D_Y (blind to the 46 expressions) and their optimizer, untrained."""
        self.D_x, self.D_y = MeshDiscriminator(self.Px, self.sx), MeshDiscriminator(self.Py, self.sy)
        for D in (self.D_x, self.D_y):
            D.ignore_expressions(self.head.expression_deltas)
        self.opt["disc"] = torch.optim.Adam(list(self.D_x.parameters()) + list(self.D_y.parameters()), LR_GAN,
                                            betas=(0.5, 0.999))

    def restart_gan(self) -> None:
        """Keep the loaded VAEs; train the CycleGAN again (from the loaded G and F, with new
        discriminators) for this run's whole budget, on the data as it is now (e.g. a completed Y2)."""
        el = {k: v for k, v in self.prog.elapsed.items() if k in ("vae_x", "vae_y")}
        el["_limit_gan"] = 0.94 * self.budget
        hist = {k: v for k, v in self.prog.history.items() if not k.startswith("gan")}
        self.prog = Progress(phase="latents", step=0, elapsed=el, history=hist)
        self.new_discriminators()
        self.t_start = time.time()

    def record(self, phase: str, step: int, losses: dict) -> None:
        h = self.prog.history.setdefault(phase, [])
        keys = self.prog.history.setdefault(phase + "_keys", list(losses.keys()))  # a resumed run keeps its columns
        h.append([step, self.prog.elapsed.get(phase, 0.0)] + [float(losses.get(k, float("nan"))) for k in keys])

    def total_elapsed(self) -> float:
        return self.prog.elapsed.get("_total", 0.0) + time.time() - self.t_start

    def phase_limit(self, ph: str) -> float:
        """Seconds for a phase, fixed when it starts: VAE_X its share; VAE_Y and the CycleGAN split what
        is left of the budget (less the final 6 %) in proportion to their shares."""
        key = "_limit_" + ph
        if key not in self.prog.elapsed:
            left = 0.94 * self.budget - self.total_elapsed()
            if ph == "vae_x":
                lim = PHASE_SHARE["vae_x"] * self.budget
            elif ph == "vae_y":
                lim = left * PHASE_SHARE["vae_y"] / (PHASE_SHARE["vae_y"] + PHASE_SHARE["gan"])
            else:
                lim = left
            self.prog.elapsed[key] = max(lim, 5.0)
        return self.prog.elapsed[key]

    # -- phases
    def run(self) -> None:
        self.out.mkdir(parents=True, exist_ok=True)
        order = ["vae_x", "vae_y", "latents", "gan", "done"]
        last_save, last_poll = time.time(), 0.0
        if self.prog.phase != "vae_x":
            self.ensure_y()
        while self.prog.phase != "done":
            ph = self.prog.phase
            if ph == "latents":
                self.compute_latents()
                self.prog.phase, self.prog.step = "gan", 0
                self.save()
                continue
            if ph == "vae_y" and self.prog.step == 0:
                self.ensure_y()
                self.copy_convs()
            if ph == "gan" and not hasattr(self, "zx"):
                self.compute_latents()
            limit = self.phase_limit(ph)
            t_phase = self.prog.elapsed.get(ph, 0.0)
            lr0 = LR_VAE if ph.startswith("vae") else LR_GAN
            while True:
                if t_phase >= limit:
                    if ph != "vae_x" or self.y_ready or not self.wait_y:
                        break
                    # VAE_X trains on (at the final learning rate) until the caricature data is complete
                    if time.time() - last_poll > 30:
                        last_poll = time.time()
                        if self.y_available():
                            break
                        if self.total_elapsed() > 0.6 * self.budget:
                            raise TranslatorDataError(f"no complete Y1 / Y2 in {self.data_dir} after "
                                                      f"{self.total_elapsed() / 60:.0f} min: write the caricature data, then --resume")
                        log("waiting for Y1 / Y2: VAE_X goes on")
                if ph == "vae_y" and time.time() - last_poll > 30 and not {"y1", "y2"} <= set(self.data):
                    last_poll = time.time()
                    if self.load_new_y():
                        log(f"VAE_Y now also trains on {sorted({'y1', 'y2'} & set(self.data))}")
                t0 = time.time()
                frac = min(t_phase / limit, 1.0)
                for g in self.opt[ph].param_groups:
                    g["lr"] = lr0 * (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * frac)))
                losses = self.vae_step(ph) if ph.startswith("vae") else self.gan_step()
                t_phase += time.time() - t0
                self.prog.elapsed[ph] = t_phase
                self.prog.step += 1
                if self.prog.step % 25 == 0 or self.prog.step == 1:
                    self.record(ph, self.prog.step, losses)
                if self.prog.step % 200 == 0:
                    log(f"{ph} step {self.prog.step} {t_phase / 60:.1f}/{limit / 60:.1f} min " +
                        " ".join(f"{k}={float(v):.4g}" for k, v in losses.items()))
                if time.time() - last_save > 120:
                    self.prog.elapsed["_total"] = self.total_elapsed()
                    self.t_start = time.time()
                    self.save()
                    last_save = time.time()
                    if ph == "gan" or ph == "vae_y":
                        self.export_early()
            self.prog.phase, self.prog.step = order[order.index(ph) + 1], 0
            self.prog.elapsed["_total"] = self.total_elapsed()
            self.t_start = time.time()
            if self.prog.phase == "vae_y":
                self.ensure_y()
            self.save()
        self.report()

    def copy_convs(self) -> None:
        """VAE_Y starts from VAE_X's convolutions (same hierarchy and channels)."""
        if self.init is not None:
            return
        own = self.vae_y.state_dict()
        last = f"dec.{len(self.vae_y.dec) - 1}."  # kept at zero: VAE_Y starts at its PCA reconstruction
        src = {k: v for k, v in self.vae_x.state_dict().items() if (k.startswith("enc.") or k.startswith("dec."))
               and not k.startswith(last) and k in own and own[k].shape == v.shape}
        self.vae_y.load_state_dict(src, strict=False)

    def vae_step(self, ph: str) -> dict:
        vae, idh, opt = (self.vae_x, self.id_x, self.opt["vae_x"]) if ph == "vae_x" else (self.vae_y, self.id_y, self.opt["vae_y"])
        if ph == "vae_x":
            b = Batcher_for(self, "x")
            idx = b.labelled(4, BATCH // 4) if len(b.id_keys) else b.random(BATCH)
            u, lab = b.tensor(idx), torch.from_numpy(self.data["x"].ids[idx])
            n_lab = len(idx) if len(b.id_keys) else 0
        else:
            parts, labs = [], []
            b1 = Batcher_for(self, "y1") if "y1" in self.data else None
            b2 = Batcher_for(self, "y2") if "y2" in self.data else None
            n2 = BATCH // 2 if b2 is not None and len(b2.id_keys) else 0
            idx2 = b2.labelled(2, n2 // 2) if n2 else np.zeros(0, int)
            idx1 = b1.random(BATCH - n2) if b1 is not None else b2.random(BATCH - n2)
            bb = b1 if b1 is not None else b2
            u = torch.cat([bb.tensor(idx1)] + ([b2.tensor(idx2)] if n2 else []))
            lab = torch.from_numpy(self.data["y2"].ids[idx2]) if n2 else torch.zeros(0, dtype=torch.long)
            # labelled shapes last: the identity loss reads the tail of the batch
            n_lab = n2
        mu, lv = vae.encode(u)
        lv = lv.clamp(-LOGVAR_LIMIT, LOGVAR_LIMIT)  # exp(lv) in L_KL and the sampling stays finite
        z = mu + torch.randn_like(mu) * torch.exp(0.5 * lv)
        out = vae.decode(z)
        rec = torch.mean(torch.abs(out - u))  # eq L_rec (mean |.| per coordinate, mm)
        kl = kl_loss(mu, lv)
        d = out - u
        lm = (self.L @ d.permute(1, 0, 2).reshape(d.shape[1], -1)).reshape(-1, len(u), 3)
        exp = torch.mean(torch.sum(lm ** 2, -1))  # eq L_exp (mm^2)
        loss = rec + MU_KL * kl + MU_EXP * exp
        lid = torch.zeros(())
        if n_lab:
            lid = id_loss(idh, mu[-n_lab:], lab.long())
            loss = loss + MU_ID * lid
        opt.zero_grad()
        loss.backward()
        gnorm = guarded_step(opt)
        return {"loss": loss.item(), "rec": rec.item(), "kl": kl.item(), "exp": exp.item(), "id": lid.item(),
                "gnorm": gnorm}

    @torch.no_grad()
    def encode_all(self, vae: MeshVAE, dom: Domain, mean: np.ndarray) -> np.ndarray:
        out = []
        for s in range(0, len(dom.u), 256):
            u = torch.from_numpy(dom.u[s:s + 256].astype(np.float32) - mean.reshape(1, -1, 3))
            out.append(vae.encode(u)[0].numpy())
        return np.concatenate(out)

    @torch.no_grad()
    def compute_latents(self) -> None:
        t = time.time()
        self.vae_x.eval(), self.vae_y.eval()
        x = self.data["x"]
        self.zx = self.encode_all(self.vae_x, x, self.mx)
        self.theta_x = self.theta_np(x.u)
        self.zy, self.theta_y, self.ylab, self.yheld = [], [], [], []
        self.y_parts = []  # (first row in the concatenated codes, domain)
        for k in ("y1", "y2"):
            if k in self.data:
                d = self.data[k]
                self.y_parts.append((sum(len(z) for z in self.zy), d))
                self.zy.append(self.encode_all(self.vae_y, d, self.my))
                self.theta_y.append(self.theta_np(d.u))
                self.ylab.append(d.ids if k == "y2" else np.full(len(d.u), -1))
                self.yheld.append(d.held)
        self.zy, self.theta_y = np.concatenate(self.zy), np.concatenate(self.theta_y)
        self.ylab, self.yheld = np.concatenate(self.ylab), np.concatenate(self.yheld)
        # real samples for the discriminators: decoded codes of real shapes (the paper's y-hat)
        self.real_fx = self.decoded_features(self.vae_x, self.D_x, self.zx[~x.held])
        self.real_fy = self.decoded_features(self.vae_y, self.D_y, self.zy[~self.yheld])
        self.gan_rng = np.random.default_rng(1)
        self.xb = Batcher(x, self.gan_rng, self.mx)
        self.y2lab = self.ylab
        log(f"latents: {len(self.zx)} X, {len(self.zy)} Y codes in {time.time() - t:.0f} s")

    def theta_np(self, u16: np.ndarray) -> np.ndarray:
        from magic_mirror_addon.translate.theta import theta_from_landmarks

        out = []
        for s in range(0, len(u16), 512):
            a = u16[s:s + 512].astype(np.float32) + self.template_mm
            n, v, _ = a.shape
            lm = (self.Lnp @ a.transpose(1, 0, 2).reshape(v, n * 3)).reshape(-1, n, 3).transpose(1, 0, 2)
            out.append(theta_from_landmarks(lm))
        return np.concatenate(out)

    @torch.no_grad()
    def decoded_features(self, vae, D, z: np.ndarray, n: int = 6000) -> torch.Tensor:
        idx = self.rng.choice(len(z), min(n, len(z)), replace=False)
        feats = [D.features(vae.decode(torch.from_numpy(z[idx[s:s + 256]]))) for s in range(0, len(idx), 256)]
        return torch.cat(feats)

    def gan_step(self) -> dict:
        rng = self.gan_rng
        xi = self.xb.labelled(4, BATCH // 4) if len(self.xb.id_keys) else self.xb.random(BATCH)
        xl = torch.from_numpy(self.data["x"].ids[xi])
        ytrain = np.nonzero(~self.yheld)[0]
        lab_pool = ytrain[self.ylab[ytrain] >= 0]
        unl_pool = ytrain[self.ylab[ytrain] < 0]
        yi2 = np.zeros(0, int)
        if len(lab_pool):
            ids = rng.choice(np.unique(self.ylab[lab_pool]), 2, replace=False)
            yi2 = np.concatenate([rng.choice(lab_pool[self.ylab[lab_pool] == i], BATCH // 4) for i in ids])
        yi1 = rng.choice(unl_pool if len(unl_pool) else ytrain, BATCH - len(yi2))
        yi = np.concatenate([yi1, yi2])
        zx = torch.from_numpy(self.zx[xi])
        zy = torch.from_numpy(self.zy[yi])
        tx = torch.from_numpy(self.theta_x[xi])
        ty = torch.from_numpy(self.theta_y[yi])
        gy, fx = self.G(zx), self.F(zy)
        my = torch.from_numpy(self.my).reshape(1, -1, 3)
        mx = torch.from_numpy(self.mx).reshape(1, -1, 3)
        mesh_y = self.vae_y.decode(gy)
        mesh_x = self.vae_x.decode(fx)
        tmpl = torch.from_numpy(self.template_mm)
        th_gy = theta_torch(mesh_y + my + tmpl, self.L, self.tp, self.tc, self.tn)
        th_fx = theta_torch(mesh_x + mx + tmpl, self.L, self.tp, self.tc, self.tn)
        feat_y, feat_x = self.D_y.features(mesh_y), self.D_x.features(mesh_x)
        adv = torch.mean((self.D_y(feat_y) - 1) ** 2) + torch.mean((self.D_x(feat_x) - 1) ** 2)  # eq L_adv (least squares)
        cyc = torch.mean(torch.abs(self.F(gy) - zx)) + torch.mean(torch.abs(self.G(fx) - zy))  # eq L_cyc
        ang = torch.mean(torch.sum((th_gy - tx) ** 2, 1)) + torch.mean(torch.sum((th_fx - ty) ** 2, 1))  # eq L_ang
        pair = pair_loss(gy, xl) if len(self.xb.id_keys) else torch.zeros(())
        dexp = torch.zeros(())
        if len(self.xb.id_keys):
            dexp = expression_difference_loss(mesh_y, self.xb.tensor(xi), BATCH // 4)
        if len(yi2):
            pair = pair + pair_loss(fx[-len(yi2):], torch.from_numpy(self.ylab[yi2]))  # eq L_pair on Y2
            dexp = dexp + expression_difference_loss(mesh_x[-len(yi2):], self.y_vertices(yi2), BATCH // 4)
        loss = MU_ADV * adv + MU_CYC * cyc + MU_ANG * ang + MU_PAIR * pair + MU_DEXP * dexp
        self.opt["gan"].zero_grad()
        loss.backward()
        guarded_step(self.opt["gan"])
        # discriminators
        ry = self.real_fy[torch.from_numpy(rng.integers(0, len(self.real_fy), BATCH))]
        rx = self.real_fx[torch.from_numpy(rng.integers(0, len(self.real_fx), BATCH))]
        dl = 0.5 * (torch.mean((self.D_y(ry) - 1) ** 2) + torch.mean(self.D_y(feat_y.detach()) ** 2)
                    + torch.mean((self.D_x(rx) - 1) ** 2) + torch.mean(self.D_x(feat_x.detach()) ** 2))
        self.opt["disc"].zero_grad()
        dl.backward()
        guarded_step(self.opt["disc"])
        return {"loss": loss.item(), "adv": adv.item(), "cyc": cyc.item(), "ang": ang.item(), "pair": pair.item(), "dexp": dexp.item(),
                "disc": dl.item()}

    def y_vertices(self, rows: np.ndarray) -> torch.Tensor:
        """(n, V, 3) mm (about the template) of caricature rows of the concatenated codes."""
        out = []
        for r in rows:
            start, dom = max((p for p in self.y_parts if p[0] <= r), key=lambda p: p[0])
            out.append(dom.u[r - start])
        return torch.from_numpy(np.stack(out).astype(np.float32))

    def export(self, path: Path, note: str) -> None:
        from .export import export_translator

        export_translator(self, path, note)

    def export_early(self) -> None:
        self.export(self.out / "translator_latest.npz", f"checkpoint at {self.prog.phase} step {self.prog.step}")

    def report(self) -> None:
        from .report import write_report

        if not hasattr(self, "zx"):
            self.compute_latents()
        self.export(self.out / "translator.npz", "final")
        rep = write_report(self)
        self.report_meta = rep
        self.export(self.out / "translator.npz", "final")  # again, with the report in its meta


_BATCHERS: dict = {}


def Batcher_for(tr: Trainer, name: str) -> Batcher:
    key = (id(tr), name)
    if key not in _BATCHERS:
        mean = tr.mx if name == "x" else tr.my
        _BATCHERS[key] = Batcher(tr.data[name], tr.rng, mean)
    return _BATCHERS[key]


def main(data_dir: Path | None, out: Path, minutes: float, resume: bool, quick: bool, caricatures: Path | None = None,
         init: Path | None = None, seed: int = 0, retrain_gan: Path | None = None) -> Path:
    torch.set_num_threads(1)
    head = load_head()
    if quick:
        data_dir = quick_data(head, out / "quick_data", seed=seed)
    if data_dir is None:
        from magic_mirror_addon.translate.data_format import DEFAULT_DATA_DIR

        data_dir = DEFAULT_DATA_DIR
    y_obj = None
    if caricatures is not None:
        from magic_mirror_addon.translate.data_format import read_obj_folder

        v = read_obj_folder(caricatures, head)  # checked first: a bad folder stops the run at once
        u = ((v - head.vertices) * 1000.0).astype(np.float16)
        y_obj = Domain("y1", u, np.full(len(u), -1), np.zeros(len(u), bool))
        log(f"caricatures: {len(u)} meshes from {caricatures}")
    data = load_data(Path(data_dir), head, seed, names=("x",))
    if y_obj is not None:
        data["y1"] = y_obj
    tr = Trainer(data, out, minutes, seed, init, data_dir=Path(data_dir))
    if resume and tr.ckpt.is_file():
        tr.load(tr.ckpt)
        log(f"resumed at {tr.prog.phase} step {tr.prog.step}")
    elif retrain_gan is not None:
        tr.load(retrain_gan)
        tr.restart_gan()
        log(f"VAEs (and G, F as the start) from {retrain_gan}: the CycleGAN trains again for {minutes:g} min")
    elif init is not None:
        tr.load(init, modules_only=True)
        tr.prog.phase = "vae_y"  # a user's caricatures: VAE_X kept, VAE_Y fine-tuned, CycleGAN retrained
        log(f"started from {init}")
    tr.run()
    return out / "translator.npz"
