"""Export of the trained translator to plain arrays (``translator.npz``) and back into torch modules.

Keys: ``meta`` (JSON string), the mesh hierarchy (``h_*``, hierarchy.py), the template-relative domain
means ``x_mean_mm`` / ``y_mean_mm`` (V*3,), and the torch state of the three inference modules under
prefixes ``ex__`` (VAE_X encoder), ``dx__`` (VAE_X decoder: the input's detail its code misses),
``g__`` (G) and ``dy__`` (VAE_Y decoder), in torch layout
(weights (out, in)). Written without pickle; loaded with ``allow_pickle=False``.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

ENC_KEYS = ("enc.", "mu.", "enc_pca.", "pca")
DEC_KEYS = ("dec_in.", "dec.", "dec_pca.", "pca")


def _select(sd, keys) -> dict[str, np.ndarray]:
    return {k: v.detach().cpu().numpy().astype(np.float32) for k, v in sd.items() if k.startswith(keys)}


def translator_arrays(tr, note: str) -> dict[str, np.ndarray]:
    from .train_translator import LATENT_X, LATENT_Y, PCA_K

    a = dict(tr.hier.to_arrays())
    tmpl = tr.template_mm.reshape(-1)
    a["x_mean_mm"] = (tmpl + tr.mx).astype(np.float32)
    a["y_mean_mm"] = (tmpl + tr.my).astype(np.float32)
    ex = _select(tr.vae_x.state_dict(), ENC_KEYS)
    ex["enc_pca.weight"] = ex["enc_pca.weight"] / ex.pop("pca_std")[None, :]  # folded: acts on raw coefficients
    dy = _select(tr.vae_y.state_dict(), DEC_KEYS)
    dy["dec_pca.weight"] = dy["dec_pca.weight"] * dy.pop("pca_std")[:, None]
    dx = _select(tr.vae_x.state_dict(), DEC_KEYS)
    dx["dec_pca.weight"] = dx["dec_pca.weight"] * dx.pop("pca_std")[:, None]
    for pre, sd in (("ex__", ex), ("dx__", dx), ("dy__", dy), ("g__", _select(tr.G.state_dict(), ("",)))):
        for k, v in sd.items():
            a[pre + k] = v
    meta = {"format": "magic-mirror-translator/1", "latent_x": LATENT_X, "latent_y": LATENT_Y, "pca_k": PCA_K,
            "n_vertices": int(len(tr.head.vertices)), "note": note,
            "steps": {k: int(v[-1][0]) for k, v in tr.prog.history.items() if not k.endswith("_keys") and v},
            "minutes": {k: round(v / 60, 2) for k, v in tr.prog.elapsed.items() if not k.startswith("_limit")}}
    if getattr(tr, "report_meta", None):
        meta["report"] = tr.report_meta
    a["meta"] = np.array(json.dumps(meta))
    return a


def write_npz(path: Path, arrays: dict[str, np.ndarray]) -> str:
    """Write deterministically (fixed zip timestamps) and return the sha256 of the file."""
    import zipfile
    import io

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        for k in sorted(arrays):
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.asanyarray(arrays[k]), allow_pickle=False)
            info = zipfile.ZipInfo(k + ".npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            z.writestr(info, buf.getvalue())
    tmp.replace(path)
    return hashlib.sha256(path.read_bytes()).hexdigest()


def extra_arrays(tr) -> dict[str, np.ndarray]:
    """The VAE half inference does not need (VAE_Y encoder ``ey__``), for the benchmark's
    reconstruction figure; same layout as translator.npz."""
    ey = _select(tr.vae_y.state_dict(), ENC_KEYS)
    ey["enc_pca.weight"] = ey["enc_pca.weight"] / ey.pop("pca_std")[None, :]
    return {"ey__" + k: v for k, v in ey.items()}


def export_translator(tr, path: Path, note: str) -> str:
    """translator.npz at ``path`` and, beside it, translator_vae_extra.npz (``extra_arrays``)."""
    write_npz(Path(path).with_name(Path(path).stem + "_vae_extra.npz"), extra_arrays(tr))
    return write_npz(path, translator_arrays(tr, note))


def torch_modules(arrays: dict[str, np.ndarray]):
    """(VAE_X with its encoder and decoder loaded, G, VAE_Y with its decoder loaded) from exported arrays."""
    import torch

    from magic_mirror_addon.translate.hierarchy import Hierarchy
    from .train_nets import Mapper, MeshVAE

    meta = json.loads(str(arrays["meta"]))
    hier = Hierarchy.from_arrays(arrays)
    k = meta["pca_k"]

    def state(pre):
        return {n[len(pre):]: torch.from_numpy(np.asarray(v)) for n, v in arrays.items() if n.startswith(pre)}

    vx = MeshVAE(hier, meta["latent_x"], np.asarray(arrays["ex__pca"]), np.ones(k, np.float32))
    vx.load_state_dict(state("ex__"), strict=False)
    if "dx__pca" in arrays:  # the decoder's own PCA basis (the encoder's is loaded above)
        dec = {n: t for n, t in state("dx__").items() if n != "pca"}
        vx.load_state_dict(dec, strict=False)
    vy = MeshVAE(hier, meta["latent_y"], np.asarray(arrays["dy__pca"]), np.ones(k, np.float32))
    vy.load_state_dict(state("dy__"), strict=False)
    g = Mapper(meta["latent_x"], meta["latent_y"])
    g.load_state_dict(state("g__"))
    return vx.eval(), g.eval(), vy.eval()
