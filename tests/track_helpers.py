"""The synthetic performance the track tests share: the template head with the astronaut's face,
rendered by Blender (magic_mirror_dev.performance, cached by content under models/cache)."""

from __future__ import annotations

N_FRAMES, FPS, SIZE, SAMPLES = 16, 24.0, 192, 2


def performance():
    from magic_mirror_dev.performance import cached_performance, load_truth, scripted_performance

    rendered = cached_performance(scripted_performance(N_FRAMES, FPS), size=SIZE, samples=SAMPLES)
    return rendered, load_truth(rendered.truth)
