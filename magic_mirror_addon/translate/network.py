"""Inference of the VAE-CycleGAN translator in numpy (never imports torch).

``Translator`` reads ``translator.npz`` (export.py) and runs E_X (regular shape -> 200-d code),
G (-> 350-d caricature code) and D_Y (-> caricature shape). What the regular code cannot hold (the
input minus its VAE_X reconstruction D_X(E_X(x)), fine detail of the landmarks and the person) is
carried over onto the caricature, as the 3D-Baseline carries over what its landmark space misses: without
it the VAE's 0.5-0.8 mm reconstruction error alone changed the landmark angles by 2.5-6.7 degrees. Shapes are head-coordinate vertices in
metres (the head template's frame, as the enrollment and the tracker produce); the networks work in
millimetres about each domain's mean. ``translate`` blends input and caricature with a strength
s in [0, 2] (0: the input, 1: the translator, above 1: further along the same displacement),
optionally per region (regions.py); ``translate_sequence`` streams frames with latent smoothing
(smoothing.py).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Iterable, Iterator

import numpy as np

from ..paths import MODELS_DIR, read_arrays
from .errors import TranslatorError
from .hierarchy import Hierarchy
from .base import TranslatorBase
from .smoothing import SMOOTH_MU, LatentSmoother

TRANSLATOR_DIR = MODELS_DIR / "translator"
TRANSLATOR_FILE = TRANSLATOR_DIR / "translator.npz"
# the VAE halves only the benchmark uses (not shipped: tools/build_extension.py skips models/bench_data)
EXTRA_FILE = MODELS_DIR / "bench_data" / "translator_vae_extra.npz"


def elu(x: np.ndarray) -> np.ndarray:
    """The exponential linear unit (alpha 1) of the networks' hidden layers."""
    return np.where(x > 0, x, np.expm1(np.minimum(x, 0)))


def _sparse_apply(S, x: np.ndarray) -> np.ndarray:
    b, v, c = x.shape
    y = S @ x.transpose(1, 0, 2).reshape(v, b * c)
    return np.ascontiguousarray(y.reshape(S.shape[0], b, c).transpose(1, 0, 2))


class _Conv:
    def __init__(self, spiral: np.ndarray, w: np.ndarray, b: np.ndarray):
        self.idx = spiral.reshape(-1).astype(np.intp)
        self.v = spiral.shape[0]
        self.wt = np.ascontiguousarray(w.T.astype(np.float32))
        self.b = b.astype(np.float32)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        g = x[:, self.idx].reshape(len(x), self.v, -1)
        return g @ self.wt + self.b


class Translator(TranslatorBase):
    """The bundled VAE-CycleGAN: encode_regular, latent_to_caricature, decode_caricature, translate."""

    def __init__(self, arrays: dict[str, np.ndarray], source: str = "translator"):
        try:
            self.meta = json.loads(str(arrays["meta"]))
            h = Hierarchy.from_arrays(arrays)
            a = {k: np.asarray(v, np.float32) for k, v in arrays.items() if "__" in k}
            self.x_mean = np.asarray(arrays["x_mean_mm"], np.float32)
            self.y_mean = np.asarray(arrays["y_mean_mm"], np.float32)
        except (KeyError, ValueError) as exc:
            raise TranslatorError(f"{source} is not a translator file ({exc}): rebuild it with "
                                  "`python -m magic_mirror_addon train-translator` or restore models/translator/") from exc
        self.source = source
        self.n_vertices = int(self.meta["n_vertices"])
        self.latent_x, self.latent_y = int(self.meta["latent_x"]), int(self.meta["latent_y"])
        self._hier = h
        self.downs = [m.astype(np.float32) for m in h.down]
        self.ups = [m.astype(np.float32) for m in h.up]
        self.coarse = h.sizes[-1]
        self.g = [(np.ascontiguousarray(a[f"g__{k}.weight"].T), a[f"g__{k}.bias"]) for k in ("skip", "l1", "l2", "l3")]
        self.encoder_x = self._encoder(a, "ex__")
        self.decoder_y = self._decoder(a, "dy__", self.y_mean)
        self.decoder_x = self._decoder(a, "dx__", self.x_mean) if "dx__dec_in.weight" in a else None
        self._encoder_y = None
        self._head = None

    def _encoder(self, a: dict[str, np.ndarray], pre: str):
        """A VAE encoder's arrays (export.py prefix ``pre``): spiral convolutions, mean head, PCA branch."""
        h = self._hier
        return ([_Conv(h.spirals[i], a[f"{pre}enc.{i}.lin.weight"], a[f"{pre}enc.{i}.lin.bias"])
                 for i in range(len(h.positions) - 1)],
                np.ascontiguousarray(a[pre + "mu.weight"].T), a[pre + "mu.bias"],
                np.ascontiguousarray(a[pre + "pca"].T),  # (V*3, k)
                np.ascontiguousarray(a[pre + "enc_pca.weight"].T))  # (k, latent)

    def _decoder(self, a: dict[str, np.ndarray], pre: str, mean: np.ndarray):
        """A VAE decoder's arrays: input map, spiral convolutions, PCA branch, the domain mean (mm)."""
        h = self._hier
        n = len(h.positions)
        return ((np.ascontiguousarray(a[pre + "dec_in.weight"].T), a[pre + "dec_in.bias"]),
                [_Conv(h.spirals[n - 2 - i], a[f"{pre}dec.{i}.lin.weight"], a[f"{pre}dec.{i}.lin.bias"]) for i in range(n - 1)],
                np.ascontiguousarray(a[pre + "dec_pca.weight"].T),  # (latent, k)
                np.ascontiguousarray(a[pre + "pca"]), mean)  # (k, V*3)

    # ---- the VAE half outside inference (bench only; translator_vae_extra.npz)
    def load_extra(self, path: Path | str | None = None) -> None:
        """Read the VAE_Y encoder (``encode_caricature``)."""
        path = Path(path) if path else EXTRA_FILE
        if not path.is_file():
            raise TranslatorError(f"{path} is missing: it is written beside translator.npz by train-translator "
                                  "(copy it to models/bench_data/)")
        with np.load(path, allow_pickle=False) as z:
            a = {k: np.asarray(z[k], np.float32) for k in z.files}
        self._encoder_y = self._encoder(a, "ey__")

    def decode_regular(self, z: np.ndarray) -> np.ndarray:
        """(N, 200) -> (N, V, 3) regular shapes D_X(z)."""
        if self.decoder_x is None:
            raise TranslatorError(f"{self.source} has no VAE_X decoder: rebuild it with train-translator")
        return self._decode(np.atleast_2d(np.asarray(z, np.float32)), self.decoder_x)

    def detail(self, V: np.ndarray, z: np.ndarray) -> np.ndarray:
        """What the regular code z = E_X(V) does not hold: V - D_X(z) (0 for a file without D_X)."""
        if self.decoder_x is None:
            return np.zeros_like(V)
        return V - self.decode_regular(z)

    def encode_caricature(self, V: np.ndarray) -> np.ndarray:
        """(N, V, 3) caricatures -> (N, 350) codes E_Y(y) (the VAE mean; needs ``load_extra``)."""
        if self._encoder_y is None:
            self.load_extra()
        return self._encode(self._vertices(V), self._encoder_y, self.y_mean)

    # ---- the three stages

    def _encode(self, V: np.ndarray, enc, mean: np.ndarray) -> np.ndarray:
        convs, mu_wt, mu_b, pca_t, pca_wt = enc
        u = V.reshape(len(V), -1) * 1000.0 - mean
        h = u.reshape(len(V), -1, 3)
        for i, conv in enumerate(convs):
            h = _sparse_apply(self.downs[i], elu(conv(h)))
        return (h.reshape(len(V), -1) @ mu_wt + mu_b + (u @ pca_t) @ pca_wt).astype(np.float32)

    def _decode(self, zc: np.ndarray, dec) -> np.ndarray:
        (w, b), convs, pca_wt, pca, mean = dec
        h = (zc @ w + b).reshape(len(zc), self.coarse, -1)
        n = len(convs)
        for i, conv in enumerate(convs):
            h = conv(_sparse_apply(self.ups[n - 1 - i], h))
            if i < n - 1:
                h = elu(h)
        out = h.reshape(len(zc), -1) + (zc @ pca_wt) @ pca + mean
        return (out / 1000.0).reshape(len(zc), -1, 3).astype(np.float32)

    def encode_regular(self, V: np.ndarray) -> np.ndarray:
        """(N, V, 3) or (V, 3) regular head vertices (metres) -> (N, 200) codes E_X(x) (the VAE mean)."""
        return self._encode(self._vertices(V), self.encoder_x, self.x_mean)

    def latent_to_caricature(self, z: np.ndarray) -> np.ndarray:
        """(N, 200) regular codes -> (N, 350) caricature codes G(z)."""
        z = np.atleast_2d(np.asarray(z, np.float32))
        (ws, bs), (w1, b1), (w2, b2), (w3, b3) = self.g
        return (z @ ws + bs + elu(elu(z @ w1 + b1) @ w2 + b2) @ w3 + b3).astype(np.float32)

    def decode_caricature(self, zc: np.ndarray) -> np.ndarray:
        """(N, 350) caricature codes -> (N, V, 3) caricature vertices D_Y(zc) (metres)."""
        return self._decode(np.atleast_2d(np.asarray(zc, np.float32)), self.decoder_y)

    def caricature(self, V: np.ndarray) -> np.ndarray:
        """(N, V, 3) -> (N, V, 3): D_Y(G(E_X(x))) + x - D_X(E_X(x)), strength 1 everywhere."""
        V = self._vertices(V)
        z = self.encode_regular(V)
        return self.decode_caricature(self.latent_to_caricature(z)) + self.detail(V, z)

    # ---- strength
    def strengths(self, strength: float = 1.0, region_strengths: dict[str, float] | None = None):
        s = self.strength_field(strength, region_strengths)
        return s if np.isscalar(s) else s[None, :, None]

    def blend(self, V: np.ndarray, C: np.ndarray, s) -> np.ndarray:
        return (V + s * (C - V)).astype(np.float32)

    def translate(self, V: np.ndarray, strength: float = 1.0, region_strengths: dict[str, float] | None = None) -> np.ndarray:
        """(N, V, 3) or (V, 3) regular vertices -> caricature vertices of the same shape: the input moved
        by ``s`` times its displacement to D_Y(G(E_X(x))), s per vertex from the (region) strengths."""
        single = np.asarray(V).ndim == 2
        Vb = self._vertices(V)
        s = self.strengths(strength, region_strengths)
        out = Vb.copy() if np.isscalar(s) and s == 0 else self.blend(Vb, self.caricature(Vb), s)
        return out[0] if single else out

    def translate_sequence(self, frames: Iterable[np.ndarray], mu: float = SMOOTH_MU, strength: float = 1.0,
                           region_strengths: dict[str, float] | None = None) -> Iterator[np.ndarray]:
        return translate_sequence(self, frames, mu, strength, region_strengths)


def translate_sequence(translator: Translator, frames: Iterable[np.ndarray], mu: float = SMOOTH_MU, strength: float = 1.0,
                       region_strengths: dict[str, float] | None = None) -> Iterator[np.ndarray]:
    """Stream frames (each (V, 3) or a chunk (n, V, 3)) to caricatures of the same shape, smoothing the
    caricature codes over time (smoothing.py, carried across chunks; mu = 0: no smoothing)."""
    if not isinstance(translator, Translator):  # the paired translator (paired.py) streams itself
        yield from translator.translate_sequence(frames, mu, strength, region_strengths)
        return
    s = translator.strengths(strength, region_strengths)
    smoother = LatentSmoother(mu)
    for chunk in frames:
        single = np.asarray(chunk).ndim == 2
        V = translator._vertices(chunk)
        z = translator.encode_regular(V)
        zs = np.stack([smoother(c) for c in translator.latent_to_caricature(z)])
        out = translator.blend(V, translator.decode_caricature(zs) + translator.detail(V, z), s)
        yield out[0] if single else out


def file_sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def read_translator(path: Path | str):
    """The translator in ``path``: the paired latent translator (paired.py, ``kind = "paired"``) or the
    VAE-CycleGAN above."""
    arrays = read_arrays(path, TranslatorError, "translator",
                         "restore models/translator/translator.npz from the repository or rebuild it with "
                         "`python -m magic_mirror_addon train-translator`", "restore or rebuild it")
    if "kind" in arrays and str(arrays["kind"]) == "paired":
        from .paired import PairedTranslator

        return PairedTranslator(arrays, str(path))
    return Translator(arrays, str(path))


_CACHE: dict[str, Translator] = {}


def load_translator(path: Path | str | None = None):
    """The translator at ``path`` (default: the bundled models/translator/translator.npz), cached."""
    key = str(Path(path) if path else TRANSLATOR_FILE)
    if key not in _CACHE:
        _CACHE[key] = read_translator(key)
    return _CACHE[key]
