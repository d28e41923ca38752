"""Identity space from MakeHuman's local head targets: sliders, their prior, and a PCA basis.

MakeHuman drives a paired target (``x-decr`` / ``x-incr``, ``-in``/``-out``, ``-down``/``-up`` ...)
with one signed slider s: ``s * incr`` for s > 0, ``|s| * decr`` for s < 0, i.e.
``s * odd + |s| * even`` with ``odd = (incr - decr) / 2`` and ``even = (incr + decr) / 2``.
Left/right targets (``l-...`` / ``r-...``) become one symmetric slider (both sides, sigma
``SIGMA``) plus one asymmetric slider (left minus right, sigma ``SIGMA_ASYM``). Single targets
(``head-oval``, ``l-ear-shape-round`` ...) are one-sided.

The prior treats every slider as independent N(0, sigma^2); its second moment about the neutral
head is B B^T with one column ``sigma * direction`` per odd, even and single direction. The shipped
identity basis is the orthonormal PCA of that moment (the SVD of B, exact, no sampling), truncated
where it keeps ``VARIANCE_KEPT`` of the variance; ``identity_sigma`` is the standard deviation along
each component, so ``shape = neutral + sum_k c_k basis_k`` with ``c_k ~ N(0, sigma_k^2)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .targets import TargetReader

IDENTITY_FOLDERS = ("head", "eyes", "nose", "mouth", "ears", "chin", "cheek", "forehead", "eyebrows")
# whole-head translations and rotation are pose, not identity (the fit solves pose separately)
EXCLUDED_PREFIXES = ("head-trans-", "head-angle-")
PAIRS = (("decr", "incr"), ("in", "out"), ("down", "up"), ("backward", "forward"),
         ("concave", "convex"), ("compress", "uncompress"))
SIGMA = 0.3  # per slider: ~0.3 gives plausible faces, larger values caricatures
SIGMA_ASYM = 0.1  # left-minus-right sliders: faces are nearly symmetric
SIGMA_SINGLE = 0.2  # one-sided shape targets (head-oval ...), |N(0, sigma)|
VARIANCE_KEPT = 0.995


@dataclass
class Slider:
    name: str  # e.g. "nose/nose-hump", "eyes/eye-bag-height (asym)"
    odd: np.ndarray  # (V, 3) metres per unit slider
    even: np.ndarray  # (V, 3); zero for one-sided sliders (their target is in ``odd``)
    sigma: float
    one_sided: bool = False


def _pair_of(name: str, names: set[str]) -> tuple[str, str, str] | None:
    for lo, hi in PAIRS:
        if name.endswith("-" + lo) and name[: -len(lo)] + hi in names:
            return f"{name}|{hi}", name, name[: -len(lo)] + hi  # stem e.g. "nose-trans-down|up"
    return None


def build_sliders(reader: TargetReader) -> list[Slider]:
    """All identity sliders, in a fixed order (folder, then name)."""
    sliders: list[Slider] = []
    for folder in IDENTITY_FOLDERS:
        names = [n for n in reader.wheel.target_names(folder) if not n.startswith(EXCLUDED_PREFIXES)]
        nameset = set(names)
        done: set[str] = set()
        raw: dict[str, tuple[np.ndarray, np.ndarray, bool]] = {}  # stem -> (odd, even, one_sided)
        for n in names:
            if n in done:
                continue
            pair = _pair_of(n, nameset)
            if pair:
                stem, lo, hi = pair
                a, b = reader.target(folder, lo), reader.target(folder, hi)
                raw[stem] = ((b - a) / 2, (b + a) / 2, False)
                done |= {lo, hi}
            else:  # the lower name of a pair sorts first, so a name reached here is single
                raw[n] = (reader.target(folder, n), np.zeros((reader.cut.n_vertices, 3)), True)
                done.add(n)
        for stem in sorted(raw):
            odd, even, one = raw[stem]
            if stem.startswith("r-") and "l-" + stem[2:] in raw:
                continue  # handled with its left twin
            if stem.startswith("l-") and "r-" + stem[2:] in raw:
                rodd, reven, _ = raw["r-" + stem[2:]]
                base = stem[2:]
                sliders.append(Slider(f"{folder}/{base}", odd + rodd, even + reven, SIGMA_SINGLE if one else SIGMA, one))
                sliders.append(Slider(f"{folder}/{base} (asym)", odd - rodd, even - reven, SIGMA_ASYM, False))
            else:
                sliders.append(Slider(f"{folder}/{stem}", odd, even, SIGMA_SINGLE if one else SIGMA, one))
    return sliders


def moment_columns(sliders: list[Slider]) -> np.ndarray:
    """(3V, n) columns whose outer product is the prior's second moment about the neutral head."""
    cols = []
    for s in sliders:
        cols.append(s.sigma * s.odd.reshape(-1))
        if not s.one_sided and np.any(s.even):
            cols.append(s.sigma * s.even.reshape(-1))
    return np.stack(cols, 1)


def pca_basis(sliders: list[Slider], variance_kept: float = VARIANCE_KEPT) -> tuple[np.ndarray, np.ndarray]:
    """Orthonormal basis (K, V, 3) and standard deviations (K,) of the slider prior (exact SVD)."""
    B = moment_columns(sliders)
    U, S, _ = np.linalg.svd(B, full_matrices=False)
    frac = np.cumsum(S**2) / np.sum(S**2)
    k = int(np.searchsorted(frac, variance_kept) + 1)
    U = U[:, :k]
    # deterministic sign: the largest-magnitude entry of each component is positive
    flip = np.sign(U[np.argmax(np.abs(U), 0), np.arange(k)])
    U = U * flip
    return U.T.reshape(k, -1, 3), S[:k]

