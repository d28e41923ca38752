"""The synthetic performance the track tests share: the template head with the astronaut's face,
rendered by Blender (magic_mirror_dev.performance, cached by content under models/cache)."""

from __future__ import annotations

N_FRAMES, FPS, SIZE, SAMPLES = 16, 24.0, 192, 2


def performance():
    from magic_mirror_dev.performance import cached_performance, load_truth, scripted_performance

    rendered = cached_performance(scripted_performance(N_FRAMES, FPS), size=SIZE, samples=SAMPLES)
    return rendered, load_truth(rendered.truth)


def event_clip(n: int, fps: float, size: int, samples: int, events: list, yaw_deg: float):
    """The template head rendered performing ``events`` ([(slice of frames, unit names)], each
    unit's weight rising 0.6 / 1 / 1 / 0.6 over its four frames) while turning from -yaw_deg to
    +yaw_deg; returns (rendered, truth)."""
    import numpy as np

    from magic_mirror_addon.head import load_head
    from magic_mirror_addon.performance import Performance
    from magic_mirror_dev.performance import cached_performance, load_truth

    names = list(load_head().expression_names)
    w = np.zeros((n, len(names)), np.float32)
    for frames, units in events:
        for k in units:
            w[frames, names.index(k)] = [0.6, 1.0, 1.0, 0.6]
    ypr = np.zeros((n, 3))
    ypr[:, 0] = np.linspace(-yaw_deg, yaw_deg, n)
    rendered = cached_performance(Performance(w, ypr, np.zeros((n, 3)), fps, names), size=size, samples=samples)
    return rendered, load_truth(rendered.truth)


def enrollment_folder(path, neutral, head):
    """A minimal enrollment folder (no views, no textures) of ``neutral`` with the template's
    expressions: what `track --subject` reads."""
    import numpy as np

    path.mkdir(parents=True)
    np.savez(path / "enrollment.npz", neutral=np.asarray(neutral, np.float32),
             expression_deltas=head.expression_deltas.astype(np.float32),
             expression_names=np.array(head.expression_names), identity=np.zeros(len(head.identity_sigma)),
             camera_K=np.zeros((0, 3, 3)), camera_R=np.zeros((0, 3, 3)), camera_t=np.zeros((0, 3)),
             image_sizes=np.zeros((0, 2), int), sh=np.zeros((0, 9, 3)))
    return path

