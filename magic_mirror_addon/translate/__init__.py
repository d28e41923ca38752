"""The 3D caricature translator (paper: "3D Style Translation"): a VAE-CycleGAN whose inference runs
in numpy. ``load_translator()`` reads the bundled ``models/translator/translator.npz``;
``Translator.translate(V, strength, region_strengths)``; ``smooth_latents`` (temporal smoothing);
``translate_sequence`` streams frames. Training (torch) is in ``magic_mirror_dev/train/``."""

from .errors import TranslatorDataError, TranslatorError
from .network import TRANSLATOR_FILE, Translator, load_translator, read_translator, translate_sequence
from .regions import REGIONS
from .smoothing import SMOOTH_MU, LatentSmoother, smooth_latents
from .theta import theta

__all__ = ["TRANSLATOR_FILE", "Translator", "TranslatorError", "TranslatorDataError", "load_translator",
           "read_translator", "translate_sequence", "REGIONS", "SMOOTH_MU", "LatentSmoother", "smooth_latents", "theta"]
