"""Torch modules of the VAE-CycleGAN (training only; imported lazily by ``train_translator``).

Shapes are handled in millimetres relative to a domain mean (``u = 1000 (x - mean)``), so the paper's
loss weights apply to losses of order one (see docs/translator.md). Every module here has a numpy
twin in ``network.py`` that reads the exported arrays; ``tests/test_translate.py`` checks they agree.
"""

from __future__ import annotations

import warnings

import numpy as np
import torch
from torch import nn
import torch.nn.functional as Fn

from magic_mirror_addon.translate.hierarchy import Hierarchy

warnings.filterwarnings("ignore", message="Sparse (CSR tensor support|invariant checks)")

ENC_CHANNELS = (8, 16, 32, 64)
DEC_CHANNELS = (64, 32, 16, 8)
ID_FEATURE = 128
ID_HIDDEN = 256
GAN_HIDDEN = 512
D_FEATURES = 64
D_HIDDEN = 256


def csr(m) -> torch.Tensor:
    m = m.tocsr()
    return torch.sparse_csr_tensor(torch.from_numpy(m.indptr.astype(np.int64)), torch.from_numpy(m.indices.astype(np.int64)),
                                   torch.from_numpy(m.data.astype(np.float32)), size=m.shape)


class SparseOp:
    """A fixed sparse matrix with its transpose precomputed (backward multiplies by it directly)."""

    def __init__(self, m):
        m = m.tocsr()
        self.S, self.T, self.shape = csr(m), csr(m.T.tocsr()), m.shape


class _SparseMM(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x, op):
        ctx.op = op
        return op.S @ x

    @staticmethod
    def backward(ctx, g):
        return ctx.op.T @ g.contiguous(), None


def sparse_apply(op, x: torch.Tensor) -> torch.Tensor:
    """(B, V, C) -> (B, V', C) with a (V', V) sparse matrix (a SparseOp or a torch CSR tensor)."""
    b, v, c = x.shape
    flat = x.permute(1, 0, 2).reshape(v, b * c)
    y = _SparseMM.apply(flat, op) if isinstance(op, SparseOp) else op @ flat
    return y.reshape(op.shape[0], b, c).permute(1, 0, 2)


class SpiralConv(nn.Module):
    """SpiralNet++ convolution: gather each vertex's spiral, one linear map of the concatenation."""

    def __init__(self, spiral: np.ndarray, cin: int, cout: int):
        super().__init__()
        self.register_buffer("idx", torch.from_numpy(spiral.astype(np.int64)).reshape(-1))
        self.v, self.l = spiral.shape
        self.lin = nn.Linear(cin * self.l, cout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b = x.shape[0]
        g = x.index_select(1, self.idx).reshape(b, self.v, -1)
        return self.lin(g)


class MeshVAE(nn.Module):
    """Spiral mesh VAE with a linear PCA branch beside the convolutions (encoder and decoder).

    The PCA branch (``k`` components of the training shapes) starts the model at the PCA
    reconstruction; the convolutional layers learn what is not linear.
    """

    def __init__(self, hier: Hierarchy, latent: int, pca_basis: np.ndarray, pca_std: np.ndarray):
        super().__init__()
        self.latent = latent
        self.downs = [SparseOp(m) for m in hier.down]
        self.ups = [SparseOp(m) for m in hier.up]
        n = len(hier.positions)
        ch_in = (3,) + ENC_CHANNELS[:-1]
        self.enc = nn.ModuleList([SpiralConv(hier.spirals[i], ch_in[i], ENC_CHANNELS[i]) for i in range(n - 1)])
        self.coarse = hier.sizes[-1]
        flat = self.coarse * ENC_CHANNELS[-1]
        self.mu = nn.Linear(flat, latent)
        self.logvar = nn.Linear(flat, latent)
        self.dec_in = nn.Linear(latent, self.coarse * DEC_CHANNELS[0])
        outs = DEC_CHANNELS[1:] + (3,)
        self.dec = nn.ModuleList([SpiralConv(hier.spirals[n - 2 - i], DEC_CHANNELS[i], outs[i]) for i in range(n - 1)])
        k = len(pca_std)
        self.register_buffer("pca", torch.from_numpy(pca_basis.astype(np.float32)))  # (k, V*3) orthonormal rows
        # the PCA maps act on coefficients divided by their std, so Adam's steps are relative to O(1) weights
        self.register_buffer("pca_std", torch.from_numpy(pca_std.astype(np.float32)))
        self.enc_pca = nn.Linear(k, latent, bias=False)
        self.dec_pca = nn.Linear(latent, k, bias=False)
        with torch.no_grad():
            self.enc_pca.weight.zero_()
            self.enc_pca.weight[:k, :k] = torch.eye(k)
            self.dec_pca.weight.zero_()
            self.dec_pca.weight[:k, :k] = torch.eye(k)
            self.mu.weight.zero_()
            self.mu.bias.zero_()
            self.logvar.weight.zero_()
            self.logvar.bias.fill_(-6.0)
            self.dec[-1].lin.weight.zero_()
            self.dec[-1].lin.bias.zero_()

    def encode(self, u: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """u: (B, V, 3) mm about the domain mean -> (mu, logvar)."""
        h = u
        for i, conv in enumerate(self.enc):
            h = sparse_apply(self.downs[i], Fn.elu(conv(h)))
        flat = h.reshape(len(u), -1)
        lin = self.enc_pca((u.reshape(len(u), -1) @ self.pca.T) / self.pca_std)
        return self.mu(flat) + lin, self.logvar(flat)

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        h = self.dec_in(z).reshape(len(z), self.coarse, DEC_CHANNELS[0])
        n = len(self.dec)
        for i, conv in enumerate(self.dec):
            h = sparse_apply(self.ups[n - 1 - i], h)
            h = conv(h)
            if i < n - 1:
                h = Fn.elu(h)
        lin = (self.dec_pca(z) * self.pca_std) @ self.pca
        return h + lin.reshape(h.shape)


class IdentityHead(nn.Module):
    """128-d face recognition feature regressed from the latent code, softmax classifier, centres."""

    def __init__(self, latent: int, n_ids: int):
        super().__init__()
        self.f1 = nn.Linear(latent, ID_HIDDEN)
        self.f2 = nn.Linear(ID_HIDDEN, ID_FEATURE)
        self.cls = nn.Linear(ID_FEATURE, max(n_ids, 1))
        self.centres = nn.Parameter(torch.zeros(max(n_ids, 1), ID_FEATURE))

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return self.f2(Fn.elu(self.f1(z)))


class Mapper(nn.Module):
    """G or F of the latent CycleGAN: a linear map plus a two-layer MLP residual."""

    def __init__(self, din: int, dout: int):
        super().__init__()
        self.skip = nn.Linear(din, dout)
        self.l1 = nn.Linear(din, GAN_HIDDEN)
        self.l2 = nn.Linear(GAN_HIDDEN, GAN_HIDDEN)
        self.l3 = nn.Linear(GAN_HIDDEN, dout)
        with torch.no_grad():
            self.l3.weight.mul_(0.1)
            self.l3.bias.zero_()

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return self.skip(z) + self.l3(Fn.elu(self.l2(Fn.elu(self.l1(z)))))


class MeshDiscriminator(nn.Module):
    """Discriminator on a decoded shape, seen through the domain's first ``D_FEATURES`` PCA coordinates."""

    def __init__(self, pca_basis: np.ndarray, pca_std: np.ndarray):
        super().__init__()
        k = min(D_FEATURES, len(pca_std))
        self.register_buffer("proj", torch.from_numpy((pca_basis[:k] / pca_std[:k, None]).astype(np.float32)))
        self.l1 = nn.Linear(k, D_HIDDEN)
        self.l2 = nn.Linear(D_HIDDEN, D_HIDDEN)
        self.l3 = nn.Linear(D_HIDDEN, 1)

    def features(self, u: torch.Tensor) -> torch.Tensor:
        return u.reshape(len(u), -1) @ self.proj.T

    def ignore_expressions(self, deltas: np.ndarray) -> None:
        """See shapes with their expression projected out (least squares on the 46 expression deltas,
        (46, V, 3)): the discriminator then judges the caricature style of the identity, which G
        should change, and not the expression statistics of the two data sets, which L_ang and
        L_dexp keep as they are (without this it separated the domains by their expressions)."""
        d = torch.from_numpy(np.asarray(deltas, np.float32).reshape(len(deltas), -1)).T  # (3V, 46)
        q, _ = torch.linalg.qr(d)
        with torch.no_grad():
            self.proj.copy_(self.proj - (self.proj @ q) @ q.T)

    def forward(self, feat: torch.Tensor) -> torch.Tensor:
        return self.l3(Fn.leaky_relu(self.l2(Fn.leaky_relu(self.l1(feat), 0.2)), 0.2))[:, 0]


def init_mapper_as_identity(m: Mapper, src_basis, src_std, src_mean, dst_basis, dst_std, dst_mean, din, dout) -> None:
    """Start G (or F) at "the same shape in the other domain": the source code's PCA part decoded
    linearly, re-expressed in the target's PCA coordinates (means in mm)."""
    ks, kd = len(src_std), len(dst_std)
    w = np.zeros((dout, din), np.float32)
    w[:kd, :ks] = (np.diag(1.0 / dst_std) @ dst_basis @ src_basis.T @ np.diag(src_std))
    b = np.zeros(dout, np.float32)
    b[:kd] = (dst_basis @ (src_mean - dst_mean)) / dst_std
    with torch.no_grad():
        m.skip.weight.copy_(torch.from_numpy(w))
        m.skip.bias.copy_(torch.from_numpy(b))
