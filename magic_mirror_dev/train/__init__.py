"""Development-only training of the caricature translator (torch): left out of the extension zip.

    data.py                   synthesis of the training domains X, Y1, Y2 and their held-out sets
    data_cli.py               ``synthesize-caricature-data``
    train_cli.py              ``train-translator``
    train_translator.py       the VAE-CycleGAN training (paper Section 4)
    train_nets.py             its torch networks
    train_vertex_cyclegan.py  the raw-vertex CycleGAN comparison
    export.py, report.py      the bundled npz and the training report

The top-level CLI reaches these commands through ``magic_mirror_addon/dev_commands.py``; the engine's
numpy inference (``magic_mirror_addon/translate/``) reads what they write.
"""

from __future__ import annotations


def add_parser(sub) -> None:
    """Both development commands (called by ``magic_mirror_addon.dev_commands``)."""
    from . import data_cli, train_cli

    data_cli.add_parser(sub)
    train_cli.add_parser(sub)
